//! Keeping the pool's other workers awake through a run of steps.
//!
//! A step is a handful of parallel loops of a few hundred microseconds each, with short
//! serial stretches between them. An idle rayon worker goes to sleep after a few
//! microseconds, and waking it (on a virtual machine, through the hypervisor) took 20 to
//! 50 microseconds here, during which the calling thread works alone. [`KeepAwake`] makes
//! the other workers poll for work instead of sleeping while it lives (they burn their
//! cores meanwhile, as MPI ranks waiting in a call do; `TALUS_NO_KEEP_AWAKE` set in the
//! environment turns this off). Which thread runs what never changes a result.
//!
//! Meant for a pool that runs the simulation only: a poller stays on its worker until the
//! guard is dropped, so work of others that such a worker was waiting on would wait too.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

thread_local! {
    /// Guards alive on this thread (a nested guard does nothing).
    static DEPTH: Cell<usize> = const { Cell::new(0) };
}

/// While alive, the current pool's other workers poll for work instead of sleeping
/// (nothing happens outside a pool, or in a pool of one thread).
pub struct KeepAwake {
    /// The stop flag and the count of pollers running, when this guard started them.
    pollers: Option<(Arc<AtomicBool>, Arc<AtomicUsize>)>,
}

impl KeepAwake {
    /// Starts polling on the other workers of the current pool.
    pub fn new() -> Self {
        let outer = DEPTH.with(|d| {
            d.set(d.get() + 1);
            d.get() == 1
        });
        static OFF: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        let off = *OFF.get_or_init(|| std::env::var_os("TALUS_NO_KEEP_AWAKE").is_some());
        let mut pollers = None;
        if let (Some(me), true, false) = (rayon::current_thread_index(), outer, off) {
            if rayon::current_num_threads() > 1 {
                let (stop, polling) = (
                    Arc::new(AtomicBool::new(false)),
                    Arc::new(AtomicUsize::new(0)),
                );
                let (s, p) = (stop.clone(), polling.clone());
                rayon::spawn_broadcast(move |ctx| {
                    // (the caller's own copy returns at once: it must never wait here for
                    // work that only it could finish)
                    if ctx.index() == me || s.load(Ordering::Acquire) {
                        return;
                    }
                    p.fetch_add(1, Ordering::AcqRel);
                    while !s.load(Ordering::Acquire) {
                        if rayon::yield_now() != Some(rayon::Yield::Executed) {
                            std::hint::spin_loop();
                        }
                    }
                    p.fetch_sub(1, Ordering::AcqRel);
                });
                pollers = Some((stop, polling));
            }
        }
        KeepAwake { pollers }
    }
}

impl Default for KeepAwake {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for KeepAwake {
    fn drop(&mut self) {
        DEPTH.with(|d| d.set(d.get() - 1));
        if let Some((stop, polling)) = &self.pollers {
            stop.store(true, Ordering::Release);
            // the pollers finish the work they took and leave
            while polling.load(Ordering::Acquire) > 0 {
                std::hint::spin_loop();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    /// Parallel work inside (nested guards too) and after a keep-awake span gives the same
    /// sums on pools of one to three threads, and the pollers leave when it ends.
    #[test]
    fn work_goes_on_and_pollers_leave() {
        for n in 1..=3 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap();
            pool.install(|| {
                let v: Vec<u64> = (0..100_000).collect();
                for _ in 0..3 {
                    let k = KeepAwake::new();
                    let inner = KeepAwake::new();
                    for _ in 0..50 {
                        assert_eq!(v.par_iter().sum::<u64>(), 4_999_950_000);
                    }
                    drop(inner);
                    assert_eq!(v.par_iter().sum::<u64>(), 4_999_950_000);
                    drop(k);
                    assert_eq!(DEPTH.with(|d| d.get()), 0);
                }
                assert_eq!(v.par_iter().map(|x| x * 2).sum::<u64>(), 9_999_900_000);
            });
        }
        // outside a pool: nothing to do
        drop(KeepAwake::new());
    }
}
