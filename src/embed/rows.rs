//! Whole rows of a row-major output computed on worker threads (`crate::threads`), for the
//! distance matrices and the matrix products of MDS.
//!
//! Every row is written by exactly one call and a call may only depend on its row indices, so the
//! result does not depend on the thread count or on which worker took which block.

use crate::threads::{default_threads, for_each_chunk};

/// At most this many threads (the target machine has two cores).
const MAX_THREADS: usize = 2;
/// Below this many inner-loop operations a job stays on the calling thread.
const PAR_MIN_WORK: usize = 1 << 18;

fn thread_count(work: usize) -> usize {
    if work < PAR_MIN_WORK {
        return 1;
    }
    default_threads().min(MAX_THREADS)
}

/// Runs `f(first_row, rows)` over contiguous blocks of whole rows of `out` (rows of `row_len`
/// elements), `work` being the job's count of inner-loop operations. On one thread `f` gets all
/// of `out` at once; on more, a few blocks per thread (for load balance when rows cost unequal
/// amounts) are claimed one at a time by workers named `embed-{t}`.
pub(super) fn par_rows<T, F>(out: &mut [T], row_len: usize, work: usize, f: F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync,
{
    if row_len == 0 || out.is_empty() {
        return;
    }
    let rows = out.len() / row_len;
    let threads = thread_count(work).min(rows);
    if threads <= 1 {
        f(0, out);
        return;
    }
    let blocks = (threads * 4).min(rows);
    let per = rows.div_ceil(blocks);
    for_each_chunk("embed", threads, &mut out[..rows * row_len], per * row_len, |block, chunk| f(block * per, chunk));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_is_written_once_with_its_index() {
        for (rows, row_len, work) in [(1000usize, 3usize, PAR_MIN_WORK), (7, 2, PAR_MIN_WORK), (50, 4, 0)] {
            let mut out = vec![0usize; rows * row_len];
            par_rows(&mut out, row_len, work, |first, block| {
                for (r, row) in block.chunks_exact_mut(row_len).enumerate() {
                    for (c, v) in row.iter_mut().enumerate() {
                        *v += (first + r) * row_len + c + 1;
                    }
                }
            });
            for (e, v) in out.iter().enumerate() {
                assert_eq!(*v, e + 1, "{rows} rows of {row_len}: element {e}");
            }
        }
    }
}
