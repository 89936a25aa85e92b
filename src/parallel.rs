//! The one worker pool of the batch tools (dataset generate, label,
//! augment, eval; calibration's corner detection): items handed out one at
//! a time to scoped threads, each thread with its own state (a renderer, a
//! detector), results in item order, and the first error stopping the rest.
//!
//! Why not one chunk per thread: items differ in cost (a steep view renders
//! slower, a failed detection tries more hypotheses), and a thread that
//! drew the expensive chunk would finish last while the others idle.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The number of worker threads for `requested` (0: one per core) and `n`
/// items: at least 1, at most `n`.
pub fn thread_count(requested: usize, n: usize) -> usize {
    let t = match requested {
        0 => std::thread::available_parallelism().map_or(1, |c| c.get()),
        t => t,
    };
    t.clamp(1, n.max(1))
}

/// Run `work(&mut state, i)` for every `i` in `0..n` on `threads` scoped
/// threads ([`thread_count`] decides how many actually run), each making
/// its own `state` with `init` first. Returns the results in index order,
/// or the first error (of `init` or `work`): once one is seen no new item
/// is started, and the items in flight finish.
pub fn map_indexed<S, T, E>(
    n: usize,
    threads: usize,
    init: impl Fn() -> Result<S, E> + Sync,
    work: impl Fn(&mut S, usize) -> Result<T, E> + Sync,
) -> Result<Vec<T>, E>
where
    T: Send,
    E: Send,
{
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let first_error: Mutex<Option<E>> = Mutex::new(None);
    let results: Mutex<Vec<Option<T>>> = Mutex::new((0..n).map(|_| None).collect());
    let fail = |e: E| {
        failed.store(true, Ordering::Relaxed);
        first_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_or_insert(e);
    };
    std::thread::scope(|s| {
        for _ in 0..thread_count(threads, n) {
            s.spawn(|| {
                let mut state = match init() {
                    Ok(state) => state,
                    Err(e) => return fail(e),
                };
                while !failed.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        return;
                    }
                    match work(&mut state, i) {
                        Ok(t) => results.lock().unwrap_or_else(|p| p.into_inner())[i] = Some(t),
                        Err(e) => return fail(e),
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    Ok(results
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .map(|r| r.expect("every item ran: no error was recorded"))
        .collect())
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicUsize;

    use super::*;

    #[test]
    fn results_come_back_in_index_order_with_per_thread_state() {
        let inits = AtomicUsize::new(0);
        let out: Result<Vec<usize>, ()> = map_indexed(
            100,
            3,
            || {
                inits.fetch_add(1, Ordering::Relaxed);
                Ok(0usize)
            },
            |seen, i| {
                *seen += 1;
                Ok(i * i)
            },
        );
        assert_eq!(out.unwrap(), (0..100).map(|i| i * i).collect::<Vec<_>>());
        assert_eq!(inits.load(Ordering::Relaxed), 3, "one state per thread");
    }

    #[test]
    fn the_first_error_stops_new_items() {
        let started = AtomicUsize::new(0);
        let out: Result<Vec<()>, String> = map_indexed(
            1000,
            2,
            || Ok(()),
            |_, i| {
                started.fetch_add(1, Ordering::Relaxed);
                if i == 10 {
                    Err(format!("item {i}"))
                } else {
                    Ok(())
                }
            },
        );
        assert_eq!(out.unwrap_err(), "item 10");
        assert!(started.load(Ordering::Relaxed) < 1000);
    }

    #[test]
    fn an_init_error_is_returned_and_no_items_are_lost_silently() {
        let out: Result<Vec<u8>, &str> =
            map_indexed(5, 2, || Err("no renderer"), |_: &mut (), _| Ok(1));
        assert_eq!(out.unwrap_err(), "no renderer");
        let none: Result<Vec<u8>, ()> = map_indexed(0, 4, || Ok(()), |_, _| Ok(1));
        assert!(none.unwrap().is_empty());
        assert_eq!(thread_count(8, 3), 3);
        assert_eq!(thread_count(2, 0), 1);
    }
}
