//! Worker threads, written once: the default count (`SM_THREADS`) and one way to run named
//! scoped workers, with one policy for everything that can go wrong.
//!
//! The policy: worker 0 runs on the caller's thread; a worker whose thread cannot be spawned runs
//! on the caller's thread after the others (fewer threads, same results); a panic in a worker is
//! resumed on the caller. Results come back in worker order, so a caller that splits its work by
//! worker index gets the same answer whatever the thread count.

use std::sync::Mutex;

/// The thread count for parallel stages: `SM_THREADS` if it is a positive number, else every core.
pub fn default_threads() -> usize {
    std::env::var("SM_THREADS")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .filter(|n: &usize| *n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Runs `work(t)` for every `t` in `0..threads` (at least one) and returns the results in that
/// order. Threads are named `{name}-{t}`.
pub fn on_threads<T: Send>(name: &str, threads: usize, work: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let threads = threads.max(1);
    std::thread::scope(|scope| {
        let work = &work;
        let spawned: Vec<Option<std::thread::ScopedJoinHandle<'_, T>>> = (1..threads)
            .map(|t| std::thread::Builder::new().name(format!("{name}-{t}")).spawn_scoped(scope, move || work(t)).ok())
            .collect();
        let mut results = Vec::with_capacity(threads);
        results.push(work(0));
        for (k, handle) in spawned.into_iter().enumerate() {
            results.push(match handle {
                Some(h) => h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)),
                None => work(k + 1),
            });
        }
        results
    })
}

/// Splits `values` into chunks of `chunk_len` (the last may be shorter) and hands each to
/// `work(chunk_index, chunk)` exactly once, the chunks claimed one at a time by `threads` workers.
pub fn for_each_chunk<T: Send>(
    name: &str,
    threads: usize,
    values: &mut [T],
    chunk_len: usize,
    work: impl Fn(usize, &mut [T]) + Sync,
) {
    if values.is_empty() {
        return;
    }
    let chunk_len = chunk_len.max(1);
    let threads = threads.clamp(1, values.len().div_ceil(chunk_len));
    let queue = Mutex::new(values.chunks_mut(chunk_len).enumerate());
    // A poisoned queue means another worker panicked: its panic is resumed by on_threads.
    on_threads(name, threads, |_| {
        while let Some((index, chunk)) = queue.lock().ok().and_then(|mut q| q.next()) {
            work(index, chunk);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_in_worker_order_on_named_threads() {
        let names = on_threads("probe", 3, |t| (t, std::thread::current().name().map(str::to_owned)));
        assert_eq!(names.iter().map(|(t, _)| *t).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert_eq!(names[1].1.as_deref(), Some("probe-1"));
        assert_eq!(names[2].1.as_deref(), Some("probe-2"));
        assert_eq!(on_threads("probe", 0, |t| t), vec![0], "zero threads still runs one worker");
    }

    #[test]
    fn every_chunk_is_handed_out_once() {
        let mut values = vec![0u32; 1003];
        for_each_chunk("probe", 4, &mut values, 10, |index, chunk| {
            for v in chunk.iter_mut() {
                *v += index as u32 + 1;
            }
        });
        for (i, v) in values.iter().enumerate() {
            assert_eq!(*v as usize, i / 10 + 1, "value {i}");
        }
    }

    #[test]
    #[should_panic(expected = "worker 1 fails")]
    fn a_worker_panic_reaches_the_caller() {
        on_threads("probe", 2, |t| assert!(t != 1, "worker 1 fails"));
    }
}
