//! The processes' log lines (`agent_log!`, on stderr, with the role and the time since start),
//! their output to stdout (`say!`, which a closed pipe does not break) and iceoryx2's own logging.

use std::time::Instant;

use iceoryx2::prelude::*;

/// Log levels of [`agent_log!`](crate::agent_log): SM_LOG=error|warn|info|debug (default info).
pub fn log_level() -> u8 {
    static LEVEL: std::sync::OnceLock<u8> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| match std::env::var("SM_LOG").as_deref() {
        Ok("error") => 0,
        Ok("warn") => 1,
        Ok("debug") => 3,
        _ => 2,
    })
}

/// Prints to stdout, ignoring a closed pipe (`sm-tap watch samples | head` must not panic).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($arg)*);
    }};
}

/// `log!(level, role, ...)`: one line on stderr, with the role and the time since start.
#[macro_export]
macro_rules! agent_log {
    ($level:expr, $role:expr, $($arg:tt)*) => {
        if $crate::process::log_level() >= $level {
            eprintln!("[{} {:>9.3}s] {}", $role, $crate::process::uptime_secs(), format_args!($($arg)*));
        }
    };
}
pub const ERROR: u8 = 0;
pub const WARN: u8 = 1;
pub const INFO: u8 = 2;
pub const DEBUG: u8 = 3;

/// Seconds since this process started (for log lines).
pub fn uptime_secs() -> f64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_secs_f64()
}

/// iceoryx2's own log output: errors only unless IOX2_LOG_LEVEL says otherwise.
pub fn quiet_iceoryx() {
    iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
}

/// Peak resident memory of this process, KiB (Linux; 0 elsewhere).
pub fn peak_memory_kib() -> u64 {
    (crate::report::peak_memory_mib() * 1024.0) as u64
}
