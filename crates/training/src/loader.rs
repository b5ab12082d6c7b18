//! A batch loader that produces batches on worker threads ahead of the training loop.
//!
//! [`Prefetcher`] calls a user function for batch indices `0..n` on `workers` threads, at most `queue_depth`
//! batches ahead of the consumer, and yields the results **in index order**, so a seeded run sees the same batch
//! sequence whatever the thread timing. Dropping it stops the workers (they finish the batch in hand).
//!
//! ```
//! let squares: Vec<usize> = training::loader::Prefetcher::new(5, 2, 2, |i| Ok::<_, String>(i * i))
//!     .collect::<Result<_, _>>()
//!     .unwrap();
//! assert_eq!(squares, vec![0, 1, 4, 9, 16]);
//! ```

use std::collections::BTreeMap;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

struct State<T> {
    /// The next index a worker may claim.
    next_claim: usize,
    /// The next index the consumer will yield.
    next_yield: usize,
    /// Finished batches waiting for their turn.
    ready: BTreeMap<usize, T>,
    stop: bool,
    /// A worker panicked inside the batch function.
    panicked: bool,
}

struct Shared<T> {
    state: Mutex<State<T>>,
    /// Signalled when a batch is finished (consumer waits) or consumed / stopped (workers wait).
    changed: Condvar,
}

impl<T> Shared<T> {
    fn lock(&self) -> MutexGuard<'_, State<T>> {
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// Ordered, bounded, multithreaded batch production (see the module docs).
pub struct Prefetcher<T: Send + 'static> {
    shared: Arc<Shared<T>>,
    workers: Vec<JoinHandle<()>>,
    n: usize,
}

impl<T: Send + 'static> Prefetcher<T> {
    /// Starts `workers` threads (at least one) producing `make(i)` for `i in 0..n_batches`, at most `queue_depth`
    /// (at least one) batches beyond the one the consumer waits for. A panic inside `make` stops the workers and
    /// the iterator ends at the first batch it lacks, rather than hanging; return errors as values (`T = Result`).
    pub fn new<F>(n_batches: usize, workers: usize, queue_depth: usize, make: F) -> Self
    where
        F: Fn(usize) -> T + Send + Sync + 'static,
    {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                next_claim: 0,
                next_yield: 0,
                ready: BTreeMap::new(),
                stop: false,
                panicked: false,
            }),
            changed: Condvar::new(),
        });
        let make = Arc::new(make);
        let depth = queue_depth.max(1);
        let handles = (0..workers.max(1).min(n_batches.max(1)))
            .map(|w| {
                let shared = Arc::clone(&shared);
                let make = Arc::clone(&make);
                std::thread::Builder::new()
                    .name(format!("prefetch-{w}"))
                    .spawn(move || worker(&shared, make.as_ref(), n_batches, depth))
                    .ok()
            })
            .collect::<Vec<_>>();
        let workers = handles.into_iter().flatten().collect();
        Self {
            shared,
            workers,
            n: n_batches,
        }
    }

    /// The number of batches this loader produces in all.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether it produces no batch.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
}

fn worker<T, F: Fn(usize) -> T>(shared: &Shared<T>, make: &F, n: usize, depth: usize) {
    loop {
        let i = {
            let mut st = shared.lock();
            loop {
                if st.stop || st.next_claim >= n {
                    return;
                }
                if st.next_claim <= st.next_yield + depth {
                    break;
                }
                st = shared.changed.wait(st).unwrap_or_else(|poisoned| poisoned.into_inner());
            }
            st.next_claim += 1;
            st.next_claim - 1
        };
        // If `make` panics, this thread ends; `Drop` of the guard below notifies so the consumer can notice.
        let guard = NotifyOnDrop(shared);
        let value = make(i);
        shared.lock().ready.insert(i, value);
        drop(guard);
    }
}

struct NotifyOnDrop<'a, T>(&'a Shared<T>);

impl<T> Drop for NotifyOnDrop<'_, T> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let mut st = self.0.lock();
            st.panicked = true;
            st.stop = true;
        }
        self.0.changed.notify_all();
    }
}

impl<T: Send + 'static> Iterator for Prefetcher<T> {
    type Item = T;

    fn next(&mut self) -> Option<T> {
        let mut st = self.shared.lock();
        if st.next_yield >= self.n {
            return None;
        }
        loop {
            let want = st.next_yield;
            if let Some(v) = st.ready.remove(&want) {
                st.next_yield += 1;
                drop(st);
                self.shared.changed.notify_all();
                return Some(v);
            }
            if st.panicked || self.workers.iter().all(|h| h.is_finished()) {
                // A worker panicked in `make` (or every worker is gone) and this batch is not ready: stop here.
                return None;
            }
            let (g, _) = self
                .shared
                .changed
                .wait_timeout(st, std::time::Duration::from_millis(200))
                .unwrap_or_else(|poisoned| poisoned.into_inner());
            st = g;
        }
    }
}

impl<T: Send + 'static> Drop for Prefetcher<T> {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.changed.notify_all();
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn yields_in_order_whatever_the_timing() {
        let out: Vec<usize> = Prefetcher::new(40, 4, 3, |i| {
            // Later batches finish first.
            std::thread::sleep(std::time::Duration::from_micros(((40 - i) * 50) as u64));
            i
        })
        .collect();
        assert_eq!(out, (0..40).collect::<Vec<_>>());
    }

    #[test]
    fn never_runs_further_ahead_than_the_queue_depth() {
        let started = Arc::new(AtomicUsize::new(0));
        let s = Arc::clone(&started);
        let mut p = Prefetcher::new(100, 3, 2, move |i| {
            s.fetch_add(1, Ordering::SeqCst);
            i
        });
        assert_eq!(p.next(), Some(0));
        std::thread::sleep(std::time::Duration::from_millis(50));
        // After yielding batch 0, workers may hold batches 1..=3 (next_yield + depth), never more.
        let n = started.load(Ordering::SeqCst);
        assert!((1..=4).contains(&n), "{n} batches started");
        drop(p);
    }

    #[test]
    fn a_panicking_batch_ends_iteration_instead_of_hanging() {
        let out: Vec<usize> = Prefetcher::new(10, 1, 1, |i| {
            assert!(i != 3, "batch 3 fails");
            i
        })
        .collect();
        assert_eq!(out, vec![0, 1, 2]);
    }

    #[test]
    fn empty_loader_yields_nothing() {
        let mut p = Prefetcher::new(0, 2, 2, |i| i);
        assert!(p.is_empty());
        assert_eq!(p.next(), None);
    }
}
