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
//! While pollers run, [`for_each_index`] (the step's and the build's loops over chunks)
//! posts its loop for them instead of going through rayon's halves: the caller and the
//! pollers take runs of indices from the two ends, and the caller spins, not sleeps, until
//! the last is done.
//!
//! Meant for a pool that runs the simulation only: a poller stays on its worker until the
//! guard is dropped, so work of others that such a worker was waiting on would wait too.

use std::any::Any;
use std::cell::Cell;
use std::ops::Range;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

thread_local! {
    /// Guards alive on this thread (a nested guard does nothing).
    static DEPTH: Cell<usize> = const { Cell::new(0) };
    /// Whether the index this thread runs now is the last of its posted loop's last run.
    static LAST_TAKEN: Cell<bool> = const { Cell::new(false) };
}

/// Inside `f(i)` of a posted loop ([`for_each_index`] and its kin, with pollers running):
/// whether `i` is the last index of the loop's last run taken (every index is taken by
/// then; the other takers may still work through the rest of their own runs, which are
/// short at a loop's end), so that it may share its work through the loop's tail
/// ([`for_each_index_tail`]) with takers that find nothing left. One index of a posted
/// loop; none in a loop that rayon runs.
pub(crate) fn is_last_taken() -> bool {
    LAST_TAKEN.with(|l| l.get())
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
                    // (sequentially consistent against the guard's drop, as in
                    // `help_posted`)
                    p.fetch_add(1, Ordering::SeqCst);
                    POLLERS.fetch_add(1, Ordering::AcqRel);
                    while !s.load(Ordering::SeqCst) {
                        if help_posted() {
                            continue;
                        }
                        if rayon::yield_now() != Some(rayon::Yield::Executed) {
                            std::hint::spin_loop();
                        }
                    }
                    POLLERS.fetch_sub(1, Ordering::AcqRel);
                    p.fetch_sub(1, Ordering::AcqRel);
                });
                pollers = Some((stop, polling));
            }
        }
        KeepAwake { pollers }
    }
}

/// Pollers running (of every live guard).
static POLLERS: AtomicUsize = AtomicUsize::new(0);

/// A loop posted by [`for_each_index`]: `f(i)` for every `i < n`.
struct Posted {
    f: *const (dyn Fn(usize) + Sync),
    /// Work a taker with no index left does until every index is done (`true`: it did
    /// some), see [`for_each_index_tail`].
    tail: Option<*const (dyn Fn() -> bool + Sync)>,
    /// The loop's indices.
    n: usize,
    /// The indices not taken yet, `front..back`, as `front | back << 32`: the poster takes
    /// them from the front, the pollers from the back, so that each works through a
    /// contiguous run (neighbouring indices touch neighbouring memory).
    left: AtomicU64,
    /// Indices done.
    done: AtomicUsize,
    /// The longest run a taker takes at once.
    max_run: u64,
    /// The first panic of a call of `f`, re-raised by the poster once all are done.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
}

impl Posted {
    /// The next run of indices from the front (`front`) or the back, if any is left: a
    /// share of what is left (`1 / (2 * threads)` of it, at least one index), so that
    /// the takers meet in few steps and end together.
    /// Also whether the run is the loop's last (no index left after it).
    fn take(&self, front: bool, threads: u64) -> Option<(Range<usize>, bool)> {
        let mut cur = self.left.load(Ordering::Acquire);
        loop {
            let (f, b) = (cur & 0xffff_ffff, cur >> 32);
            if f >= b {
                return None;
            }
            let k = ((b - f) / (2 * threads)).clamp(1, self.max_run);
            let (new, r) = if front {
                (cur + k, f..f + k)
            } else {
                (cur - (k << 32), b - k..b)
            };
            match self
                .left
                .compare_exchange_weak(cur, new, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => {
                    let last = (new & 0xffff_ffff) >= new >> 32;
                    return Some((r.start as usize..r.end as usize, last));
                }
                Err(now) => cur = now,
            }
        }
    }

    /// Takes runs of indices and calls `f` on them until none are left. A panic of `f` is
    /// kept (the first one) and the index counted as done, so that the poster never waits
    /// for an index that will not finish, and re-raises it.
    fn work(&self, front: bool) {
        let threads = POLLERS.load(Ordering::Acquire) as u64 + 1;
        while let Some((r, last_run)) = self.take(front, threads) {
            let k = r.len();
            let end = r.end;
            for i in r {
                // SAFETY: the closure outlives the posting (the poster waits for every
                // index to be done and every poller to leave).
                let f = unsafe { &*self.f };
                LAST_TAKEN.with(|l| l.set(last_run && i + 1 == end));
                if let Err(e) = std::panic::catch_unwind(AssertUnwindSafe(|| f(i))) {
                    let mut p = self.panic.lock().unwrap_or_else(|e| e.into_inner());
                    p.get_or_insert(e);
                }
            }
            LAST_TAKEN.with(|l| l.set(false));
            self.done.fetch_add(k, Ordering::AcqRel);
        }
        if let Some(t) = self.tail {
            // SAFETY: as `f`.
            let t = unsafe { &*t };
            loop {
                let did = self.call_tail(t);
                if did == Some(true) {
                    continue;
                }
                if did.is_none() {
                    break;
                }
                if self.done.load(Ordering::Acquire) >= self.n {
                    // (work handed out by the last indices before this look)
                    while self.call_tail(t) == Some(true) {}
                    break;
                }
                std::hint::spin_loop();
            }
        }
    }

    /// One call of the tail; `None` when it panicked (the panic kept as `f`'s).
    fn call_tail(&self, t: &(dyn Fn() -> bool + Sync)) -> Option<bool> {
        match std::panic::catch_unwind(AssertUnwindSafe(t)) {
            Ok(did) => Some(did),
            Err(e) => {
                let mut p = self.panic.lock().unwrap_or_else(|e| e.into_inner());
                p.get_or_insert(e);
                None
            }
        }
    }
}

/// The loop posted now (null: none).
static POSTED: AtomicPtr<Posted> = AtomicPtr::new(std::ptr::null_mut());
/// Pollers holding the posted loop.
static HELPING: AtomicUsize = AtomicUsize::new(0);

/// Takes indices of the posted loop until none are left; `false` when none was posted.
fn help_posted() -> bool {
    let t = POSTED.load(Ordering::Acquire);
    if t.is_null() {
        return false;
    }
    // (sequentially consistent, as the poster's withdrawal below: otherwise each side
    // could read the other's variable before its own write is seen, the poster then
    // freeing a loop a helper is entering)
    HELPING.fetch_add(1, Ordering::SeqCst);
    // (the poster withdraws its loop, then waits for HELPING to fall to 0: a loop still
    // posted after the count was raised stays alive until it is lowered)
    if POSTED.load(Ordering::SeqCst) == t {
        // SAFETY: see above.
        unsafe { &*t }.work(false);
    }
    HELPING.fetch_sub(1, Ordering::AcqRel);
    true
}

/// `f(i)` for every `i < n`, in parallel. With pollers running ([`KeepAwake`]) the loop
/// is posted: the caller takes runs of indices from the front, the pollers from the back
/// (each run a share of what is left), and nobody sleeps, the caller spinning until the
/// last index is done (rayon's halves left one of two threads idle for part of a loop,
/// and the caller waiting for a stolen half could fall asleep, whose waking took tens of
/// microseconds here). Without pollers, or inside another posted loop, rayon runs it.
/// Which thread runs an index never changes a result. A panic of `f` is raised here once
/// every index is done. A run is at most [`MAX_RUN`] indices: a thread descheduled by a
/// busy host holds no more than that while the others take the rest.
pub fn for_each_index<F: Fn(usize) + Sync>(n: usize, f: F) {
    for_each_index_runs(n, MAX_RUN, f)
}

/// The longest run of indices [`for_each_index`] hands out at once (each side still
/// works through contiguous indices, run after run). Unbounded runs (a quarter of a loop
/// at first on two threads) against runs of 8, alternated 12 times each way on the
/// benchmark (`tools/alternate_bench.sh`, 2 threads): medians 1.9% and 2.4% slower.
pub const MAX_RUN: u64 = 8;

/// [`for_each_index`] with runs of at most `max_run` indices (1: every index taken alone,
/// for loops whose work gathers in a few indices).
pub(crate) fn for_each_index_runs<F: Fn(usize) + Sync>(n: usize, max_run: u64, f: F) {
    posted_loop(n, max_run, &f, None)
}

/// [`for_each_index`], where a thread that finds no index left calls `tail` (again while
/// it returns `true`, else until every index is done, then until it returns `false`)
/// instead of waiting idle: work the last indices hand out (the pair loop's last sums,
/// in parts) is shared by whoever is free. When this returns, every `f(i)` and every
/// `tail()` call is done, and `tail()` has returned `false` after the last `f(i)` (here,
/// once more, on any path).
pub(crate) fn for_each_index_tail<F: Fn(usize) + Sync, T: Fn() -> bool + Sync>(
    n: usize,
    f: F,
    tail: T,
) {
    posted_loop(n, MAX_RUN, &f, Some(&tail));
    while tail() {}
}

/// The loop of [`for_each_index_runs`] and [`for_each_index_tail`].
fn posted_loop(
    n: usize,
    max_run: u64,
    f: &(dyn Fn(usize) + Sync),
    tail: Option<&(dyn Fn() -> bool + Sync)>,
) {
    use rayon::prelude::*;
    if POLLERS.load(Ordering::Acquire) == 0 || n < 2 || n > u32::MAX as usize {
        (0..n).into_par_iter().for_each(f);
        return;
    }
    // SAFETY: the lifetimes are erased for the pollers, which stop using the loop before
    // this function returns (it waits for every index to be done, withdraws the loop,
    // and waits for HELPING to reach 0).
    let dynf: &'static (dyn Fn(usize) + Sync) = unsafe { std::mem::transmute(f) };
    // SAFETY: as `f`.
    let tail: Option<&'static (dyn Fn() -> bool + Sync)> =
        tail.map(|t| unsafe { std::mem::transmute(t) });
    let posted = Posted {
        f: dynf,
        tail: tail.map(|t| t as *const _),
        n,
        left: AtomicU64::new((n as u64) << 32),
        done: AtomicUsize::new(0),
        max_run: max_run.max(1),
        panic: Mutex::new(None),
    };
    let p = &posted as *const Posted as *mut Posted;
    if POSTED
        .compare_exchange(std::ptr::null_mut(), p, Ordering::AcqRel, Ordering::Acquire)
        .is_err()
    {
        (0..n).into_par_iter().for_each(f);
        return;
    }
    posted.work(true);
    while posted.done.load(Ordering::Acquire) < n {
        std::hint::spin_loop();
    }
    // (a store then a load of another variable, against the helpers' increment then
    // load: both sequentially consistent, or the store may still wait in this core's
    // store buffer when the load runs, see `help_posted`)
    POSTED.store(std::ptr::null_mut(), Ordering::SeqCst);
    while HELPING.load(Ordering::SeqCst) > 0 {
        std::hint::spin_loop();
    }
    let panic = posted.panic.into_inner().unwrap_or_else(|e| e.into_inner());
    if let Some(e) = panic {
        std::panic::resume_unwind(e);
    }
}

/// `f(range)` for the consecutive blocks of `block` indices covering `0..len`, in parallel
/// as [`for_each_index`].
pub(crate) fn for_each_block<F: Fn(Range<usize>) + Sync>(len: usize, block: usize, f: F) {
    let block = block.max(1);
    for_each_index(len.div_ceil(block), |b| {
        f(b * block..((b + 1) * block).min(len))
    });
}

/// `f(i, &mut items[i])` for every item, in parallel as [`for_each_index`].
pub(crate) fn for_each_mut<T: Send, F: Fn(usize, &mut T) + Sync>(items: &mut [T], f: F) {
    let n = items.len();
    let shared = crate::shared::SharedMut::new(items);
    // SAFETY: every index is taken once.
    for_each_index(n, |i| f(i, unsafe { shared.get_mut(i) }));
}

/// [`for_each_mut`] with a tail, as [`for_each_index_tail`].
pub(crate) fn for_each_mut_tail<T: Send, F: Fn(usize, &mut T) + Sync, G: Fn() -> bool + Sync>(
    items: &mut [T],
    f: F,
    tail: G,
) {
    let n = items.len();
    let shared = crate::shared::SharedMut::new(items);
    // SAFETY: every index is taken once.
    for_each_index_tail(n, |i| f(i, unsafe { shared.get_mut(i) }), tail);
}

/// [`for_each_mut`] with every item taken alone (see [`for_each_index_runs`]).
pub(crate) fn for_each_mut_single<T: Send, F: Fn(usize, &mut T) + Sync>(items: &mut [T], f: F) {
    let n = items.len();
    let shared = crate::shared::SharedMut::new(items);
    // SAFETY: every index is taken once.
    for_each_index_runs(n, 1, |i| f(i, unsafe { shared.get_mut(i) }));
}

/// `out[i] = f(i)` for every `i < n`, in parallel as [`for_each_index`] (`out` is resized
/// to `n`, keeping its room between calls); the caller reduces `out` in order.
pub(crate) fn map_into<R: Send + Clone, F: Fn(usize) -> R + Sync>(
    n: usize,
    out: &mut Vec<R>,
    fill: R,
    f: F,
) {
    crate::shared::resize_roomy(out, n, fill);
    for_each_mut(&mut out[..n], |i, o| *o = f(i));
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
            stop.store(true, Ordering::SeqCst);
            // the pollers finish the work they took and leave (a poller counted after
            // this load sees the stop at its first look)
            while polling.load(Ordering::SeqCst) > 0 {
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

    /// `f(threads, guard)` inside pools of one to three threads, without and with a
    /// keep-awake guard (whose pollers are up before `f` runs, so that its loops are
    /// posted unless another test's loop is).
    fn on_pools(mut f: impl FnMut(usize, Option<&KeepAwake>) + Send) {
        for threads in 1..=3 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                for awake in [false, true] {
                    let k = awake.then(KeepAwake::new);
                    if let Some((_, polling)) = k.as_ref().and_then(|k| k.pollers.as_ref()) {
                        while polling.load(Ordering::SeqCst) < threads - 1 {
                            std::hint::spin_loop();
                        }
                    }
                    f(threads, k.as_ref());
                }
            });
        }
    }

    /// Every index of a posted loop runs once, with and without pollers, on pools of one
    /// to three threads, for short and long loops and a loop inside a loop.
    #[test]
    fn every_index_runs_once() {
        use std::sync::atomic::AtomicU32;
        on_pools(|_, _| {
            for n in [0usize, 1, 2, 3, 7, 100, 5000] {
                for runs in [u64::MAX, 1, 3] {
                    let seen: Vec<AtomicU32> = (0..n).map(|_| AtomicU32::new(0)).collect();
                    for_each_index_runs(n, runs, |i| {
                        seen[i].fetch_add(1, Ordering::Relaxed);
                    });
                    assert!(
                        seen.iter().all(|c| c.load(Ordering::Relaxed) == 1),
                        "n = {n}, runs of {runs}"
                    );
                }
                let mut items = vec![0u32; n];
                for_each_mut_single(&mut items, |i, x| *x += i as u32 + 1);
                assert!(items.iter().enumerate().all(|(i, &x)| x == i as u32 + 1));
            }
            let seen: Vec<AtomicU32> = (0..300).map(|_| AtomicU32::new(0)).collect();
            for_each_index(30, |i| {
                for_each_index(10, |j| {
                    seen[10 * i + j].fetch_add(1, Ordering::Relaxed);
                })
            });
            assert!(seen.iter().all(|c| c.load(Ordering::Relaxed) == 1));
            let mut v = vec![0usize; 1000];
            for_each_mut(&mut v, |i, x| *x = 2 * i);
            assert!(v.iter().enumerate().all(|(i, &x)| x == 2 * i));
            let mut out = Vec::new();
            map_into(77, &mut out, 0usize, |i| i * i);
            assert_eq!(out, (0..77).map(|i| i * i).collect::<Vec<_>>());
        });
    }

    /// The work a loop's last index hands out to the tail runs once, all of it before the
    /// loop returns, on pools of one to three threads, with and without pollers; one index
    /// of a posted loop is told it was the last taken.
    #[test]
    fn the_tail_runs_what_the_last_index_hands_out() {
        use std::sync::atomic::AtomicU32;
        let mut told_any = 0;
        on_pools(|threads, _| {
            for (n, m) in [(1usize, 5usize), (2, 1), (40, 64), (300, 17)] {
                let (finished, handed, next) = (
                    AtomicUsize::new(0),
                    AtomicUsize::new(0),
                    AtomicUsize::new(0),
                );
                let ran: Vec<AtomicU32> = (0..m).map(|_| AtomicU32::new(0)).collect();
                let take = || {
                    let i = next.load(Ordering::Relaxed);
                    if i < handed.load(Ordering::Acquire)
                        && next
                            .compare_exchange(i, i + 1, Ordering::AcqRel, Ordering::Relaxed)
                            .is_ok()
                    {
                        ran[i].fetch_add(1, Ordering::Relaxed);
                        return true;
                    }
                    // (a lost race: the caller calls again)
                    i < handed.load(Ordering::Acquire)
                };
                let last_taken = AtomicUsize::new(0);
                for_each_index_tail(
                    n,
                    |_| {
                        if is_last_taken() {
                            last_taken.fetch_add(1, Ordering::Relaxed);
                        }
                        if finished.fetch_add(1, Ordering::AcqRel) + 1 == n {
                            handed.store(m, Ordering::Release);
                        }
                    },
                    take,
                );
                assert!(
                    ran.iter().all(|c| c.load(Ordering::Relaxed) == 1),
                    "{threads} threads, n = {n}, m = {m}"
                );
                // one last index when the loop was posted (with pollers, of this
                // pool or of another test's, and two indices or more), none when
                // rayon ran it (as it does while another test's loop is posted)
                let told = last_taken.into_inner();
                assert!(told <= (n > 1) as usize, "{told} told");
                told_any += told;
                assert!(!is_last_taken());
            }
        });
        assert!(told_any > 0, "no posted loop told its last index");
    }

    /// A panic in a loop reaches the caller (a posted loop's once every index is done),
    /// and the next loop runs as usual.
    #[test]
    fn a_panic_reaches_the_caller() {
        use std::sync::atomic::AtomicU32;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        pool.install(|| {
            let _k = KeepAwake::new();
            let ran = AtomicU32::new(0);
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                for_each_index(200, |i| {
                    ran.fetch_add(1, Ordering::Relaxed);
                    if i == 137 {
                        panic!("index {i}");
                    }
                })
            }));
            let msg = r.expect_err("the panic is raised");
            assert_eq!(
                msg.downcast_ref::<String>().map(|s| s.as_str()),
                Some("index 137")
            );
            // (all 200 ran when posted; rayon, which runs the loop when another test's
            // loop is posted meanwhile, may stop early)
            assert!((1..=200).contains(&ran.load(Ordering::Relaxed)));
            let sum = AtomicUsize::new(0);
            for_each_index(100, |i| {
                sum.fetch_add(i, Ordering::Relaxed);
            });
            assert_eq!(sum.load(Ordering::Relaxed), 4950);
        });
    }
}
