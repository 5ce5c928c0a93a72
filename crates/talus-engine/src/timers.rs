//! Per-phase wall-clock timers, kept in release builds so every run can say where its
//! time went.

use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// The phases of a time step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Ghosts, binning, list build, history carry, sorting, insertion/deletion.
    Neighbor,
    /// Pair kernel and the per-particle force gather.
    Pair,
    /// Wall forces, gravity, freezing.
    Walls,
    /// Both velocity-Verlet half steps and the skin check.
    Integrate,
    /// Everything else (ghost updates, diagnostics, outputs driven by the engine).
    Other,
    /// Messages between processes (domain decomposition only).
    Comm,
}

/// Accumulated seconds per phase.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timers {
    /// Neighbour phase.
    pub neighbor: f64,
    /// Pair phase.
    pub pair: f64,
    /// Wall phase.
    pub walls: f64,
    /// Integration phase.
    pub integrate: f64,
    /// Other.
    pub other: f64,
    /// Messages between processes.
    #[serde(default)]
    pub comm: f64,
}

impl Timers {
    /// Adds the time since `since` to `phase` and returns now.
    #[inline]
    pub fn lap(&mut self, phase: Phase, since: Instant) -> Instant {
        let now = Instant::now();
        let dt = (now - since).as_secs_f64();
        match phase {
            Phase::Neighbor => self.neighbor += dt,
            Phase::Pair => self.pair += dt,
            Phase::Walls => self.walls += dt,
            Phase::Integrate => self.integrate += dt,
            Phase::Other => self.other += dt,
            Phase::Comm => self.comm += dt,
        }
        now
    }

    /// Sum of all phases.
    pub fn total(&self) -> f64 {
        self.neighbor + self.pair + self.walls + self.integrate + self.other + self.comm
    }

    /// `self - earlier`, phase by phase.
    pub fn since(&self, earlier: &Timers) -> Timers {
        Timers {
            neighbor: self.neighbor - earlier.neighbor,
            pair: self.pair - earlier.pair,
            walls: self.walls - earlier.walls,
            integrate: self.integrate - earlier.integrate,
            other: self.other - earlier.other,
            comm: self.comm - earlier.comm,
        }
    }

    /// `(name, seconds)` for every phase, in a fixed order.
    pub fn named(&self) -> [(&'static str, f64); 6] {
        [
            ("neighbor", self.neighbor),
            ("pair", self.pair),
            ("walls", self.walls),
            ("integrate", self.integrate),
            ("other", self.other),
            ("comm", self.comm),
        ]
    }
}

/// Per-thread tallies of the pair loop (the pair kernels and the sums over lower partners
/// made inside it): how long each worker of the pool was busy in it against the loop's
/// wall time, and how many pairs its kernels went through in how long, so that a run on
/// several threads can say whether its threads waited or were slowed (a host's other
/// work, shared caches). Workers are the pool's (`rayon::current_thread_index`; the
/// caller of the loop is one of them); a pool larger than the tally when the loop starts
/// grows it first.
#[derive(Debug, Default)]
pub struct ThreadTally {
    slots: Vec<TallySlot>,
    /// Summed wall time of the pair loops, nanoseconds.
    loop_ns: u64,
}

/// One worker's counters, a cache line pair of its own (no false sharing between
/// workers).
#[derive(Debug, Default)]
#[repr(align(128))]
pub(crate) struct TallySlot {
    busy_ns: AtomicU64,
    kernel_ns: AtomicU64,
    pairs: AtomicU64,
    contacts: AtomicU64,
}

impl TallySlot {
    /// Adds a chunk's kernel: `pairs` pairs, `contacts` of them touching, in `kernel_ns`,
    /// and `busy_ns` for the whole of the chunk's work.
    #[inline]
    pub(crate) fn add(&self, pairs: u64, contacts: u64, kernel_ns: u64, busy_ns: u64) {
        self.pairs.fetch_add(pairs, Ordering::Relaxed);
        self.contacts.fetch_add(contacts, Ordering::Relaxed);
        self.kernel_ns.fetch_add(kernel_ns, Ordering::Relaxed);
        self.busy_ns.fetch_add(busy_ns, Ordering::Relaxed);
    }
}

/// What one worker did in the pair loops since the last [`ThreadTally::reset`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThreadShare {
    /// Its busy time over the loops' wall time (0 to 1, a little above for rounding).
    pub busy: f64,
    /// Pairs its kernels went through.
    pub pairs: u64,
    /// Of those, the pairs in contact (the kernels' second pass, the contact law, runs
    /// on these only, so the time a pair depends on their share, which differs between
    /// regions of a heap and so between workers).
    pub contacts: u64,
    /// Nanoseconds in its kernels.
    pub kernel_ns: u64,
}

impl ThreadShare {
    /// Nanoseconds of kernel a pair (NaN when it took none).
    pub fn ns_per_pair(&self) -> f64 {
        if self.pairs > 0 {
            self.kernel_ns as f64 / self.pairs as f64
        } else {
            f64::NAN
        }
    }
}

impl ThreadTally {
    /// Room for `threads` workers (allocates only when the pool is larger than before).
    pub(crate) fn fit(&mut self, threads: usize) {
        if self.slots.len() < threads {
            self.slots.resize_with(threads, TallySlot::default);
        }
    }

    /// The calling worker's counters (the first one outside a pool).
    #[inline]
    pub(crate) fn slot(&self) -> &TallySlot {
        let i = rayon::current_thread_index().unwrap_or(0);
        &self.slots[i.min(self.slots.len() - 1)]
    }

    /// Adds a pair loop's wall time.
    pub(crate) fn add_loop(&mut self, ns: u64) {
        self.loop_ns += ns;
    }

    /// Zeroes every count.
    pub fn reset(&mut self) {
        self.loop_ns = 0;
        for s in &mut self.slots {
            *s = TallySlot::default();
        }
    }

    /// Summed wall time of the pair loops since the last reset, seconds.
    pub fn loop_seconds(&self) -> f64 {
        self.loop_ns as f64 * 1e-9
    }

    /// Every worker's share, in the pool's order, up to the last that took part.
    pub fn shares(&self) -> Vec<ThreadShare> {
        let last = self
            .slots
            .iter()
            .rposition(|s| s.busy_ns.load(Ordering::Relaxed) > 0)
            .map_or(0, |k| k + 1);
        self.slots[..last]
            .iter()
            .map(|s| {
                let busy = s.busy_ns.load(Ordering::Relaxed) as f64;
                ThreadShare {
                    busy: if self.loop_ns > 0 {
                        busy / self.loop_ns as f64
                    } else {
                        0.0
                    },
                    pairs: s.pairs.load(Ordering::Relaxed),
                    contacts: s.contacts.load(Ordering::Relaxed),
                    kernel_ns: s.kernel_ns.load(Ordering::Relaxed),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Shares are each worker's own counts over the loops' wall time, in the pool's
    /// order up to the last worker that took part; a reset zeroes them.
    #[test]
    fn shares_are_each_workers_counts() {
        let mut t = ThreadTally::default();
        t.fit(3);
        // outside a pool: the first slot
        t.slot().add(100, 60, 1_000, 1_500);
        t.slots[2].add(50, 20, 1_000, 2_000);
        t.add_loop(4_000);
        t.add_loop(1_000);
        assert!((t.loop_seconds() - 5e-6).abs() < 1e-18);
        let s = t.shares();
        assert_eq!(s.len(), 3);
        assert_eq!((s[0].busy, s[0].pairs, s[0].contacts), (0.3, 100, 60));
        assert_eq!((s[0].kernel_ns, s[0].ns_per_pair()), (1_000, 10.0));
        assert_eq!((s[1].busy, s[1].pairs), (0.0, 0));
        assert!(s[1].ns_per_pair().is_nan());
        assert_eq!((s[2].busy, s[2].pairs, s[2].contacts), (0.4, 50, 20));
        assert_eq!(s[2].ns_per_pair(), 20.0);
        // a larger pool grows the tally, a smaller one keeps it
        t.fit(2);
        assert_eq!(t.slots.len(), 3);
        t.fit(5);
        assert_eq!(t.slots.len(), 5);
        assert_eq!(t.shares().len(), 3);
        t.reset();
        assert!(t.shares().is_empty());
        assert_eq!(t.loop_seconds(), 0.0);
        // inside a pool, each worker its own slot
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        pool.broadcast(|ctx| t.slot().add(ctx.index() as u64 + 1, 0, 1, 1));
        let s = t.shares();
        assert_eq!((s.len(), s[0].pairs, s[1].pairs), (2, 1, 2));
    }
}
