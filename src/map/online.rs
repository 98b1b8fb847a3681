//! The online, incremental mapper (in progress).
