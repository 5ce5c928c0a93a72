//! `talus bench`: the heap benchmark of `tests/data/lammps/bench/` (the LAMMPS input
//! `in.bench` run by Talus with the same physics) and a scaling benchmark on larger beds.

use crate::lammps_io::particles_from_data;
use std::path::Path;
use std::time::Instant;
use talus_engine::{
    ContactParams, ContactTable, Domain, ParticleInit, SimConfig, Simulation, Timers, Wall,
    WallSide,
};
use talus_formats::lammps::LammpsData;

/// The flowing-heap snapshot of the LAMMPS benchmark (35,506 spheres), embedded.
pub const HEAP_SNAPSHOT: &[u8] = include_bytes!("../tests/data/lammps/bench/heap_snapshot.data.gz");

/// Mobile kinetic energy after 2000 steps in LAMMPS' `log.np1`.
pub const LAMMPS_KE_2000: f64 = 8805.7998;

/// The snapshot as a data file.
pub fn heap_snapshot() -> LammpsData {
    let name = Path::new("heap_snapshot.data.gz");
    LammpsData::from_bytes(name, HEAP_SNAPSHOT, crate::lammps_io::overlap_reads())
        .expect("embedded snapshot parses")
}

/// The neighbour skin of LAMMPS' `in.bench` (cm).
pub const BENCH_SKIN: f64 = 0.01;

/// A bed of about `n` particles for the scaling benchmark: the snapshot tiled along its
/// periodic width as often as needed, then cut at the x below which `n` particles lie
/// (the cut face flows out over the lengthened box during the run). `skin` as for
/// [`heap_bench_simulation`].
pub fn bed_simulation(n: usize, skin: f64) -> Simulation {
    let copies = n.div_ceil(HEAP_SNAPSHOT_PARTICLES).max(1);
    let mut sim = heap_bench_simulation(copies, skin);
    let p = &sim.particles;
    let mut xs: Vec<f64> = (0..p.len()).map(|s| p.x[s][0]).collect();
    if n < xs.len() {
        xs.sort_by(f64::total_cmp);
        let cut = xs[n];
        let keep: Vec<ParticleInit> = (0..p.len())
            .filter(|&s| p.x[s][0] < cut)
            .map(|s| p.get(s))
            .collect();
        sim = Simulation::new(sim.config.clone(), &keep);
    }
    sim
}

/// The same simulation spread over the processes of `comm` (unchanged for one process).
pub fn distribute(sim: Simulation, comm: talus_engine::CommRef) -> Simulation {
    if comm.size() == 1 {
        return sim;
    }
    let parts: Vec<ParticleInit> = (0..sim.particles.len())
        .map(|s| sim.particles.get(s))
        .collect();
    Simulation::new_distributed(sim.config.clone(), &parts, comm)
}

/// Spheres in the benchmark snapshot.
pub const HEAP_SNAPSHOT_PARTICLES: usize = 35_506;

/// `in.bench` as a simulation: the box lengthened to 13 cm in x, periodic in y, frozen
/// type-1 base, floor and left `wall/gran` walls, the paper's `gran/hertz/history` law,
/// dt = 1e-5 s, gravity 981 cm/s^2, neighbour skin `skin` ([`BENCH_SKIN`] = 0.01 cm is
/// in.bench's). `copies_y` tiles the snapshot along its periodic width to make a bigger bed
/// (1 = the benchmark itself).
pub fn heap_bench_simulation(copies_y: usize, skin: f64) -> Simulation {
    let data = heap_snapshot();
    let law = ContactParams::paper_cgs();
    let ly = data.hi[1] - data.lo[1];
    let domain = Domain {
        lo: data.lo,
        hi: [13.0, data.lo[1] + ly * copies_y as f64, data.hi[2]],
        periodic: [false, true, false],
        walls: vec![
            Wall {
                axis: 2,
                position: 0.0,
                side: WallSide::Above,
                params: law,
            },
            Wall {
                axis: 0,
                position: 0.0,
                side: WallSide::Above,
                params: law,
            },
        ],
        outflow: vec![],
    };
    let mut cfg = SimConfig::new(domain, ContactTable::uniform(2, law), 1e-5, skin);
    cfg.gravity = [0.0, 0.0, -981.0];
    let base = particles_from_data(&data, &[1]);
    let max_id = base.iter().map(|p| p.id).max().unwrap_or(0);
    let mut all: Vec<ParticleInit> = Vec::with_capacity(base.len() * copies_y);
    for c in 0..copies_y {
        for p in &base {
            let mut q = p.clone();
            q.id = p.id + c as u64 * (max_id + 1);
            q.x[1] += c as f64 * ly;
            all.push(q);
        }
    }
    Simulation::new(cfg, &all)
}

/// What one benchmark run measured.
#[derive(Debug, Clone)]
pub struct BenchResult {
    /// Particles.
    pub particles: usize,
    /// Steps timed.
    pub steps: u64,
    /// Threads used.
    pub threads: usize,
    /// Seconds for set-up (first list build and force evaluation).
    pub setup_s: f64,
    /// Seconds for the timed steps.
    pub run_s: f64,
    /// Per-phase seconds of the timed steps.
    pub phases: Timers,
    /// Neighbour builds during the timed steps.
    pub builds: u64,
    /// Checks of the relative rule during the timed steps, those that kept the lists, and
    /// their seconds.
    pub checks: (u64, u64, f64),
    /// Of the checks that failed, those on a particle having moved the largest
    /// displacement allowed (`talus_engine::skin_check::FAR_SKINS` skins).
    pub failed_far: u64,
    /// Movers tested for missed contacts in all checks, those searched for their
    /// candidates, and those not tested because they were known to be apart.
    pub movers: (u64, u64, u64),
    /// Seconds in the parts of the neighbour build (bin, rows, concat, place, incidence,
    /// ghosts).
    pub build_parts: [f64; 6],
    /// Pairs in the half list at the end.
    pub pairs: usize,
    /// Contacts at the end.
    pub contacts: usize,
    /// Mobile translational kinetic energy at the end.
    pub kinetic_energy: f64,
    /// State checksum at the end.
    pub checksum: u64,
    /// Heap allocations during the second half of the timed steps (steady state).
    pub steady_allocations: Option<u64>,
    /// Heap bytes in use after set-up, per particle.
    pub bytes_per_particle: Option<f64>,
    /// Heap bytes in use after the timed steps, per particle (what set-up and the steps
    /// added: the steady state's).
    pub bytes_per_particle_end: Option<f64>,
    /// Each worker's busy share of the pair loops' wall time and its kernels' time a
    /// pair, over the timed steps (this process's pool).
    pub pair_threads: Vec<talus_engine::ThreadShare>,
    /// Summed wall time of the pair loops over the timed steps, seconds.
    pub pair_loop_s: f64,
    /// Over the timed steps: pair loops whose force entries used the pool, chunks that
    /// got a slot, chunks that found none ([`Simulation::entry_pool_counts`]).
    pub entry_pool: [u64; 3],
}

impl BenchResult {
    /// Particle-steps per second of the timed steps.
    pub fn rate(&self) -> f64 {
        self.particles as f64 * self.steps as f64 / self.run_s
    }
}

/// Heap counters a benchmark can read (allocations so far, live bytes); the binary installs
/// a counting allocator and passes its readers.
pub type HeapCounters = (fn() -> u64, fn() -> i64);

/// Runs `steps` steps of a simulation and measures them.
pub fn run_bench(mut sim: Simulation, steps: u64, heap: Option<HeapCounters>) -> BenchResult {
    // (the workers poll from here on, through the set-up's loops too; the guard's own
    // few allocations are made before the heap is read)
    let _awake = talus_engine::KeepAwake::new();
    let bytes_before = heap.map(|h| (h.1)());
    let t0 = Instant::now();
    sim.setup();
    let setup_s = t0.elapsed().as_secs_f64();
    let bytes_per_particle = heap
        .zip(bytes_before)
        .map(|(h, b)| ((h.1)() - b) as f64 / sim.particles.len() as f64);
    let timers0 = sim.timers;
    let builds0 = sim.neighbor.builds;
    let pool0 = sim.entry_pool_counts();
    let ck = &sim.skin_check;
    let checks0 = (ck.checks, ck.kept, ck.seconds);
    let fails0 = (ck.failed_far, ck.tested, ck.searched, ck.apart);
    let parts0 = sim.neighbor.build_seconds;
    sim.tally.reset();
    let t1 = Instant::now();
    sim.run(steps / 2);
    let allocs_mid = heap.map(|h| (h.0)());
    sim.run(steps - steps / 2);
    let steady_allocations = heap.zip(allocs_mid).map(|(h, a)| (h.0)() - a);
    // (the steps' own buffers, the check's caches of movers among them, grow past set-up's)
    let bytes_per_particle_end = heap
        .zip(bytes_before)
        .map(|(h, b)| ((h.1)() - b) as f64 / sim.particles.len() as f64);
    let run_s = t1.elapsed().as_secs_f64();
    BenchResult {
        particles: {
            let mut n = [sim.particles.len() as u64];
            sim.comm().sum_u64s(&mut n);
            n[0] as usize
        },
        steps,
        threads: rayon::current_num_threads(),
        setup_s,
        run_s,
        phases: sim.timers.since(&timers0),
        builds: sim.neighbor.builds - builds0,
        checks: {
            let ck = &sim.skin_check;
            (
                ck.checks - checks0.0,
                ck.kept - checks0.1,
                ck.seconds - checks0.2,
            )
        },
        failed_far: sim.skin_check.failed_far - fails0.0,
        movers: (
            sim.skin_check.tested - fails0.1,
            sim.skin_check.searched - fails0.2,
            sim.skin_check.apart - fails0.3,
        ),
        build_parts: std::array::from_fn(|k| sim.neighbor.build_seconds[k] - parts0[k]),
        pairs: sim.neighbor.n_pairs(),

        contacts: sim.stats.contacts,
        kinetic_energy: sim.kinetic_energy().0,
        checksum: sim.checksum(),
        // (over all processes)
        steady_allocations: steady_allocations.map(|a| {
            let mut v = [a];
            sim.comm().sum_u64s(&mut v);
            v[0]
        }),
        bytes_per_particle,
        bytes_per_particle_end,
        entry_pool: {
            let c = sim.entry_pool_counts();
            std::array::from_fn(|k| c[k] - pool0[k])
        },
        pair_threads: sim.tally.shares(),
        pair_loop_s: sim.tally.loop_seconds(),
    }
}

/// The report's line on the pair loop's threads: the loops' summed wall time, each
/// worker's busy share of it, its kernels' nanoseconds a pair (and all workers' together)
/// and its pairs' share in contact, in the pool's order. A waiting worker shows as a
/// smaller busy share; workers slowed by working at once as a time a pair together above
/// one thread's. The workers take their chunks from the two ends of the particle order,
/// whose pairs differ (their share in contact, for one), so their own times a pair differ
/// with the region as much as with their speed.
pub fn pair_threads_line(r: &BenchResult) -> String {
    let each = |f: &dyn Fn(&talus_engine::ThreadShare) -> String| {
        r.pair_threads.iter().map(f).collect::<Vec<_>>().join(" ")
    };
    // (all workers' kernel time over all pairs: against one thread's, what working at
    // once costs each)
    let (kernel, pairs) = r
        .pair_threads
        .iter()
        .fold((0u64, 0u64), |(k, n), t| (k + t.kernel_ns, n + t.pairs));
    format!(
        "pair loop threads: {:.3} s; busy {}; kernels {} ns a pair (together {:.2}); {} contacts a pair",
        r.pair_loop_s,
        each(&|t| format!("{:.1}%", 100.0 * t.busy)),
        each(&|t| format!("{:.2}", t.ns_per_pair())),
        kernel as f64 / pairs.max(1) as f64,
        each(&|t| format!("{:.3}", t.contacts as f64 / t.pairs.max(1) as f64)),
    )
}

/// The report printed by `talus bench`.
pub fn report(name: &str, r: &BenchResult) -> String {
    let mut s = String::new();
    use std::fmt::Write;
    let _ = writeln!(
        s,
        "talus bench {name}: {} particles, {} steps, {} threads",
        r.particles, r.steps, r.threads
    );
    let _ = writeln!(s, "setup: {:.3} s; steps: {:.3} s", r.setup_s, r.run_s);
    let _ = writeln!(s, "particle-steps per second: {:.4e}", r.rate());
    let _ = writeln!(
        s,
        "time per particle-step: {:.1} ns",
        1e9 * r.run_s / (r.particles as f64 * r.steps as f64)
    );
    let total = r.phases.total().max(1e-300);
    let _ = write!(s, "phases:");
    for (n, t) in r.phases.named() {
        let _ = write!(s, " {n} {t:.3} s ({:.1}%)", 100.0 * t / total);
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "{}", pair_threads_line(r));
    let _ = writeln!(
        s,
        "neighbour build parts: bin {:.3} s, rows {:.3} s, concat {:.3} s, place {:.3} s, incidence {:.3} s, ghosts {:.3} s",
        r.build_parts[0], r.build_parts[1], r.build_parts[2], r.build_parts[3], r.build_parts[4], r.build_parts[5]
    );
    let _ = writeln!(
        s,
        "neighbour builds: {}; pairs in half list: {}; contacts: {}",
        r.builds, r.pairs, r.contacts
    );
    let _ = writeln!(
        s,
        "neighbour checks (relative rule): {}, {} kept the lists, {:.3} s",
        r.checks.0, r.checks.1, r.checks.2
    );
    let failed = r.checks.0 - r.checks.1;
    let _ = writeln!(
        s,
        "failed checks: {} on a particle moved {} skins, {} on a missed contact; movers tested: {:.0} a check, known apart: {:.0} a check, searched: {:.0} a build",
        r.failed_far,
        talus_engine::skin_check::FAR_SKINS,
        failed - r.failed_far,
        r.movers.0 as f64 / r.checks.0.max(1) as f64,
        r.movers.2 as f64 / r.checks.0.max(1) as f64,
        r.movers.1 as f64 / r.builds.max(1) as f64
    );
    let [loops, slots, none] = r.entry_pool;
    if loops > 0 {
        let _ = writeln!(
            s,
            "pair force entries: a pool in {loops} of {} steps; {:.1} chunks a step got a slot, {:.1} found none",
            r.steps,
            slots as f64 / loops as f64,
            none as f64 / loops as f64
        );
    } else {
        let _ = writeln!(s, "pair force entries: the lists' layout");
    }
    if let (Some(a), Some(b)) = (r.steady_allocations, r.bytes_per_particle) {
        let _ = writeln!(s, "heap after set-up: {b:.0} bytes per particle; allocations during the last {} steps: {a}", r.steps - r.steps / 2);
    }
    if let Some(e) = r.bytes_per_particle_end {
        let _ = writeln!(s, "heap after the steps: {e:.0} bytes per particle");
    }
    let _ = writeln!(s, "mobile kinetic energy: {:.7}", r.kinetic_energy);
    let _ = write!(s, "state checksum: {:016x}", r.checksum);
    s
}

/// Cost of writing analysis samples: `count` samples of the simulation's current state
/// (gathered view with contacts, encoding, atomic write to a temporary directory), in
/// seconds per sample, and the bytes of one sample.
pub fn sampling_cost(sim: &mut Simulation, count: usize) -> (f64, usize) {
    sim.setup();
    let dir = std::env::temp_dir().join(format!("talus-sample-cost-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let t = Instant::now();
    let mut bytes = 0;
    for _ in 0..count {
        let view = sim.global_view(true);
        let s = crate::output::sample(&view, sim);
        let b = s.to_bytes();
        bytes = b.len();
        talus_formats::io::write_atomic(&dir.join("sample.bin"), &b).expect("temporary sample");
    }
    let per = t.elapsed().as_secs_f64() / count.max(1) as f64;
    let _ = std::fs::remove_dir_all(&dir);
    (per, bytes)
}

/// How much more work `threads` busy cores do than one, for four kinds of loop, as
/// `(name, throughput ratio)`: a chain of dependent scalar multiply-adds (latency-bound),
/// sums streaming over arrays larger than the caches (bound by memory bandwidth), and
/// independent AVX2 and AVX-512 fused multiply-adds (bound by the vector units; left out
/// where the CPU lacks them). Each loop is timed alone on one thread, then on
/// `threads` threads at once (best of three each); the ratio is `threads * t_1 / t_n`. On
/// cores of their own every compute ratio is near `threads`; cores that share a physical
/// core's units give less for the vector loops, and a memory bus shared by the cores less
/// for the stream. This bounds what a program limited by the one or the other can gain
/// from threads on the machine.
pub fn core_scaling(threads: usize) -> Vec<(&'static str, f64)> {
    type Kernel = fn(u64) -> f64;
    let mut kernels: Vec<(&'static str, Kernel, u64)> = vec![
        ("scalar dependent multiply-add", scalar_chain, 150_000_000),
        ("memory stream (sum of 256 MB per thread)", stream_sum, 8),
    ];
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY (in the closures' callees): the features were detected.
            kernels.push((
                "AVX2 fused multiply-add",
                |n| unsafe { fma_avx2(n) },
                1_500_000_000,
            ));
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            kernels.push((
                "AVX-512 fused multiply-add",
                |n| unsafe { fma_avx512(n) },
                1_500_000_000,
            ));
        }
    }
    let best = |f: &dyn Fn() -> f64| (0..3).map(|_| f()).fold(f64::INFINITY, f64::min);
    kernels
        .into_iter()
        .map(|(name, k, n)| {
            let one = best(&|| {
                let t = Instant::now();
                std::hint::black_box(k(n));
                t.elapsed().as_secs_f64()
            });
            let all = best(&|| {
                let t = Instant::now();
                std::thread::scope(|s| {
                    for _ in 0..threads {
                        s.spawn(|| std::hint::black_box(k(n)));
                    }
                });
                t.elapsed().as_secs_f64()
            });
            (name, threads as f64 * one / all)
        })
        .collect()
}

/// `n` sums over an array of 256 MB of its own (allocated and filled first, not timed
/// apart: the fill is one more pass).
fn stream_sum(n: u64) -> f64 {
    let v = vec![std::hint::black_box(1.0f64); 32 << 20];
    let mut s = 0.0;
    for _ in 0..n {
        // four independent sums, so that the loop waits on memory, not on additions
        let mut a = [0.0f64; 4];
        for c in v.chunks_exact(4) {
            for k in 0..4 {
                a[k] += c[k];
            }
        }
        s += a.iter().sum::<f64>();
    }
    s
}

/// `n` dependent scalar multiply-adds.
fn scalar_chain(n: u64) -> f64 {
    let (mut x, a, b) = (1.0f64, std::hint::black_box(0.999_999_9), 1e-7);
    for _ in 0..n {
        x = x * a + b;
    }
    x
}

/// `n` AVX2 fused multiply-adds of four lanes, eight independent chains.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_avx2(n: u64) -> f64 {
    use std::arch::x86_64::*;
    let (m, c) = (
        _mm256_set1_pd(std::hint::black_box(0.999_999_9)),
        _mm256_set1_pd(std::hint::black_box(1e-7)),
    );
    let mut acc = [_mm256_set1_pd(std::hint::black_box(1.0)); 8];
    for _ in 0..n / 8 {
        for a in &mut acc {
            *a = _mm256_fmadd_pd(*a, m, c);
        }
    }
    let mut out = [0.0f64; 4];
    let s = acc
        .iter()
        .fold(_mm256_setzero_pd(), |s, a| _mm256_add_pd(s, *a));
    _mm256_storeu_pd(out.as_mut_ptr(), s);
    out.iter().sum()
}

/// `n` AVX-512 fused multiply-adds of eight lanes, eight independent chains.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_avx512(n: u64) -> f64 {
    use std::arch::x86_64::*;
    let (m, c) = (
        _mm512_set1_pd(std::hint::black_box(0.999_999_9)),
        _mm512_set1_pd(std::hint::black_box(1e-7)),
    );
    let mut acc = [_mm512_set1_pd(std::hint::black_box(1.0)); 8];
    for _ in 0..n / 8 {
        for a in &mut acc {
            *a = _mm512_fmadd_pd(*a, m, c);
        }
    }
    let s = acc
        .iter()
        .fold(_mm512_setzero_pd(), |s, a| _mm512_add_pd(s, *a));
    _mm512_reduce_add_pd(s)
}
