//! One simulation: particles, box, contact laws, and the time step.
//!
//! # Phases of one step ([`Simulation::step`])
//! 1. **Initial integration** (`fix nve/sphere`): `v += dt/2 F/m`, `x += dt v`,
//!    `w += dt/2 T/I` with `I = 0.4 m R^2`; frozen particles are skipped. The largest
//!    displacement since the last neighbour build is measured on the way.
//! 2. **Neighbours**: if the lists miss a contact ([`crate::skin_check`]: under the
//!    default rule, the ghosts are moved and the particles that moved half the skin or
//!    more searched; under LAMMPS' rule, once one did), or
//!    particles are waiting to be inserted or deleted: wrap periodic coordinates, delete
//!    particles in outflow regions and those asked for, insert waiting particles, sort
//!    spatially (every `sort_every` builds), build ghosts and lists, carry histories by id.
//!    Otherwise copy positions and velocities to the ghosts.
//! 3. **Forces**: every pair of the half list (in parallel, each pair writes its own
//!    state), then per particle, in parallel: the sum over its partners in id order,
//!    gravity, the walls in order, and `F = T = 0` for frozen particles.
//! 4. **Final integration**: `v += dt/2 F/m`, `w += dt/2 T/I`.
//!
//! Velocity-dependent forces therefore see half-step velocities, as in LAMMPS.

use crate::comm::{CommRef, Reader, Writer};
use crate::contact::ContactParams;
use crate::decomp::Decomposition;
use crate::domain::Domain;
use crate::neighbor::{build_periodic_ghosts, chunk, NeighborList, PairForce, CHUNK};
use crate::pair_kernel::{pair_rows_chunk, KernelView, Rows, TouchingStore};
use crate::particles::{ParticleInit, Particles, PermuteScratch};
use crate::shared::SharedMut;
use crate::skin_check::{
    ghost_halo, ChunkMoved, NeighborCheck, SkinCheck, FAR_SKINS, FAST_SKINS, MOVER_NORM,
};
use crate::timers::{Phase, ThreadTally, Timers};
use crate::vec3::{Vec3, ZERO};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Contact laws for every pair of particle types.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactTable {
    /// Number of particle types.
    pub n_types: usize,
    /// `params[ti * n_types + tj]`, symmetric.
    pub params: Vec<ContactParams>,
}

impl ContactTable {
    /// The same law for every pair of `n_types` types.
    pub fn uniform(n_types: usize, p: ContactParams) -> Self {
        ContactTable {
            n_types,
            params: vec![p; n_types * n_types],
        }
    }

    /// Sets the law of types `a` and `b` (both orders).
    pub fn set(&mut self, a: usize, b: usize, p: ContactParams) {
        self.params[a * self.n_types + b] = p;
        self.params[b * self.n_types + a] = p;
    }

    /// The law of types `a` and `b`.
    #[inline(always)]
    pub fn get(&self, a: u32, b: u32) -> &ContactParams {
        &self.params[a as usize * self.n_types + b as usize]
    }
}

/// Everything about a simulation that is not particle state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// The box.
    pub domain: Domain,
    /// Contact laws between particle types.
    pub contacts: ContactTable,
    /// Gravitational acceleration (length/time^2).
    pub gravity: Vec3,
    /// Time step (time).
    pub dt: f64,
    /// Neighbour skin (length). LAMMPS `neighbor` distance.
    pub skin: f64,
    /// Sort particles spatially every this many neighbour builds (0: never). Results do
    /// not depend on it.
    pub sort_every: u64,
    /// A contact overlap above this fraction of the smaller diameter is a blow-up.
    pub max_overlap_fraction: f64,
    /// When the neighbour lists are rebuilt ([`crate::skin_check`]).
    #[serde(default)]
    pub neighbor_check: NeighborCheck,
    /// How the slabs of several processes are balanced (speed only).
    #[serde(default)]
    pub balance: crate::decomp::Balance,
}

impl SimConfig {
    /// A configuration with the given box and laws and LAMMPS-like defaults.
    pub fn new(domain: Domain, contacts: ContactTable, dt: f64, skin: f64) -> Self {
        SimConfig {
            domain,
            contacts,
            gravity: ZERO,
            dt,
            skin,
            sort_every: 20,
            max_overlap_fraction: 0.5,
            neighbor_check: NeighborCheck::default(),
            balance: crate::decomp::Balance::default(),
        }
    }
}

/// Running totals of particles entering and leaving.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FlowCounters {
    /// Particles inserted.
    pub inserted: u64,
    /// Mass inserted.
    pub inserted_mass: f64,
    /// Particles deleted by outflow regions.
    pub outflow: u64,
    /// Mass deleted by outflow regions.
    pub outflow_mass: f64,
    /// Particles deleted on request.
    pub deleted: u64,
}

/// Diagnostics of the last force evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    /// Largest contact overlap divided by the smaller diameter of the pair (walls: the
    /// particle's diameter).
    pub max_overlap_fraction: f64,
    /// Ids of that contact (`u64::MAX` as second id for a wall).
    pub max_overlap_ids: (u64, u64),
    /// A particle with a non-finite position, velocity or force, if any.
    pub nonfinite: Option<u64>,
    /// Number of pairs in contact.
    pub contacts: usize,
}

impl StepStats {
    /// No contact, no overlap yet (ids `u64::MAX`), nothing non-finite.
    pub fn none() -> Self {
        StepStats {
            max_overlap_ids: (u64::MAX, u64::MAX),
            ..Default::default()
        }
    }
}

/// Why a simulation is not to be continued.
#[derive(Clone, Debug, PartialEq)]
pub struct BlowUp {
    /// Step at which it was detected.
    pub step: u64,
    /// Particle ids involved.
    pub ids: Vec<u64>,
    /// What happened.
    pub cause: String,
}

impl std::fmt::Display for BlowUp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "blow-up at step {}: {} (particle ids {:?})",
            self.step, self.cause, self.ids
        )
    }
}

/// Particle state saved in a checkpoint (locals only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EngineState {
    /// Step number.
    pub step: u64,
    /// Particles.
    pub particles: Vec<ParticleInit>,
    /// Force and torque of the last evaluation, per particle.
    pub force_torque: Vec<(Vec3, Vec3)>,
    /// Position at the last neighbour build, per particle.
    pub x_at_build: Vec<Vec3>,
    /// Wall histories, `n_walls` per particle.
    pub wall_history: Vec<Vec3>,
    /// Nonzero pair histories per particle: `(partner id, history)` for partners of higher id.
    pub pair_history: Vec<Vec<(u64, Vec3)>>,
    /// Flow counters.
    pub counters: FlowCounters,
    /// Neighbour builds so far.
    pub builds: u64,
    /// Per particle: listed with the fast list skin at the last build
    /// ([`crate::skin_check::FAST_SKINS`]), so that a restore rebuilds the same lists.
    #[serde(default)]
    pub fast: Vec<bool>,
}

/// A running simulation.
pub struct Simulation {
    /// Box, laws, step parameters.
    pub config: SimConfig,
    /// Particle arrays.
    pub particles: Particles,
    /// Neighbour lists and pair states.
    pub neighbor: NeighborList,
    /// Steps completed.
    pub step: u64,
    /// Time spent per phase.
    pub timers: Timers,
    /// Per-thread busy time and pair-kernel speed in the pair loop.
    pub tally: ThreadTally,
    /// Inflow and outflow totals.
    pub counters: FlowCounters,
    /// Diagnostics of the last force evaluation.
    pub stats: StepStats,
    pending_insert: Vec<ParticleInit>,
    pending_delete: Vec<u64>,
    /// Set by [`Simulation::request_rebuild`]: rebuild the lists at the next step.
    pub(crate) rebuild_requested: bool,
    r_max: f64,
    ready: bool,
    restored: bool,
    order: Vec<u32>,
    scratch: PermuteScratch,
    /// Which locals stay at a rebuild (outflow and deletions), kept between builds.
    keep: Vec<bool>,
    /// The ids and masses of the particles gone at a rebuild (kept likewise).
    gone: Vec<(u64, f64)>,
    chunk_stats: Vec<StepStats>,
    /// Nanoseconds of pair kernels of each chunk of owner rows since the last build (kept
    /// only when the slabs are balanced by time), and the locals then (for
    /// [`Decomposition::balance_weighted`]).
    chunk_ns: Vec<std::sync::atomic::AtomicU64>,
    timed_locals: usize,
    /// Every process's statistics of the step, gathered ([`Simulation::globalize_stats`]).
    stats_gathered: Vec<u8>,
    /// Per chunk of locals at the last initial integration: the largest squared
    /// displacement since the build in units of each particle's list skin squared, the
    /// number of movers and the largest squared speed of the drift (`skin_check`).
    chunk_moved: Vec<ChunkMoved>,
    /// The movers of each chunk (indices within the chunk), from the chunk's first slot.
    movers: Vec<u32>,
    /// Whether the next step's initial integration is done already (by the end of the
    /// last step's force computation, inside [`Simulation::run`]).
    pre_integrated: bool,
    /// Whether the locals' force and torque hold zeros for the next force computation's
    /// sums: the end of the last one, with the next step's integration (so only inside
    /// [`Simulation::run`], where nothing reads them in between), zeroed them after use.
    sums_zeroed: bool,
    /// Per chunk: what the end of the force computation found (see [`ChunkEnd`]).
    chunk_ends: Vec<ChunkEnd>,
    /// The locals that may touch a wall before the next build (slots, increasing):
    /// those whose distance to some wall at the build was below their radius and two skins
    /// (every displacement stays below one skin between builds).
    near_walls: Vec<u32>,
    /// The walls `near_walls` was made for (at every build; the locals change at builds
    /// only).
    near_walls_for: Vec<crate::wall::Wall>,
    /// Walls on every particle at every step, not on the near list (a check for tests).
    walls_on_all: bool,
    /// Scratch of the near list: per block of locals, its near ones.
    near_parts: Vec<Vec<u32>>,
    chunk_bounds: Vec<usize>,
    /// Which chunks' lower entries each chunk's pair kernels write, for the sums made as
    /// soon as they are complete.
    gather_deps: GatherDeps,
    /// Where the pairs' force entries live in each pair loop (`crate::entries`).
    entry_pool: crate::entries::EntryPool,
    /// Whether every force evaluation keeps the pairs' forces for
    /// [`Simulation::contacts`] ([`Simulation::set_keep_pair_forces`]).
    keep_pair_forces: bool,
    /// The next force evaluation keeps them ([`Simulation::keep_pair_forces_once`]).
    keep_once: bool,
    /// The domain decomposition when the simulation runs on several processes.
    pub decomp: Option<Decomposition>,
    kick: Vec<Kick>,
    /// Per local, from the last build: its list skin (the skin, or [`FAST_SKINS`] skins
    /// for a fast particle under the relative rule).
    skins: Vec<f64>,
    /// The largest list skin of the last build over all processes.
    s_max: f64,
    /// Scratch: a maximum per block of slots.
    block_max: Vec<f64>,
    /// Per slot, from the last build: the list radius `R + (s_i - skin) / 2`.
    list_radius: Vec<f64>,
    /// The largest of `list_radius`.
    l_max: f64,
    /// After a restore, until its lists are rebuilt: the ids listed with the fast skin at
    /// the saved build (sorted).
    restored_fast: Option<Vec<u64>>,
    /// The counts of [`NeighborCheck::Relative`]'s checks.
    pub skin_check: SkinCheck,
    /// Force of each wall on each local touching it in the last force evaluation
    /// (`n_walls` per local; entries of walls not touched are stale, and never read:
    /// `contacts()` reads the walls that `Wall::apply` found touching).
    pub(crate) wall_force: Vec<Vec3>,
    /// Whether `wall_force` belongs to the current state (not after a restore).
    pub(crate) wall_force_fresh: bool,
}

/// Whether slot `s` gets the fast list skin at a build: from its velocity, or after a
/// restore whose lists are not rebuilt yet (`saved`: the ids listed with the fast skin at
/// the saved build, sorted) from the saved build's list.
fn fast_slot(p: &Particles, saved: Option<&[u64]>, dt: f64, skin: f64, s: usize) -> bool {
    match saved {
        Some(ids) => ids.binary_search(&p.id[s]).is_ok(),
        None => crate::skin_check::is_fast(p.v[s], dt, skin),
    }
}

/// Per-particle half-step factors of `fix nve/sphere`, `dt/2 / m` and
/// `dt/2 / 0.4 / (R^2 m)`, refreshed at every neighbour build (same bits as computing them
/// every step), and `1 / s_i^2` of the particle's list skin (displacements are measured
/// in it).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
struct Kick {
    linear: f64,
    angular: f64,
    inv_skin_sq: f64,
}

impl Simulation {
    /// A simulation of `particles` (ids must be unique).
    pub fn new(config: SimConfig, particles: &[ParticleInit]) -> Self {
        let n_walls = config.domain.walls.len();
        let skin = config.skin;
        let mut sim = Simulation {
            config,
            particles: Particles::new(n_walls),
            neighbor: NeighborList::new(skin),
            step: 0,
            timers: Timers::default(),
            tally: ThreadTally::default(),
            counters: FlowCounters::default(),
            stats: StepStats::default(),
            pending_insert: Vec::new(),
            pending_delete: Vec::new(),
            rebuild_requested: false,
            r_max: 0.0,
            ready: false,
            restored: false,
            order: Vec::new(),
            scratch: PermuteScratch::default(),
            keep: Vec::new(),
            gone: Vec::new(),
            chunk_stats: Vec::new(),
            chunk_ns: Vec::new(),
            timed_locals: 0,
            chunk_moved: Vec::new(),
            stats_gathered: Vec::new(),
            movers: Vec::new(),
            pre_integrated: false,
            sums_zeroed: false,
            chunk_ends: Vec::new(),
            near_walls: Vec::new(),
            near_walls_for: Vec::new(),
            walls_on_all: false,
            near_parts: Vec::new(),
            chunk_bounds: Vec::new(),
            gather_deps: GatherDeps::default(),
            entry_pool: Default::default(),
            keep_pair_forces: true,
            keep_once: false,
            decomp: None,
            kick: Vec::new(),
            skins: Vec::new(),
            s_max: 0.0,
            block_max: Vec::new(),
            list_radius: Vec::new(),
            l_max: 0.0,
            restored_fast: None,
            skin_check: SkinCheck::default(),
            wall_force: Vec::new(),
            wall_force_fresh: false,
        };
        sim.particles.reserve(particles.len());
        for p in particles {
            sim.r_max = sim.r_max.max(p.radius);
            sim.particles.push(p);
        }
        sim
    }

    /// A simulation of `particles` spread over the processes of `comm` (every process
    /// passes the same particles and keeps those in its slab). With one process this is
    /// [`Simulation::new`].
    pub fn new_distributed(config: SimConfig, particles: &[ParticleInit], comm: CommRef) -> Self {
        if comm.size() == 1 {
            return Self::new(config, particles);
        }
        let r_max = particles.iter().map(|q| q.radius).fold(0.0, f64::max);
        let d = Self::initial_decomposition(&config, comm, r_max, particles.iter().map(|q| q.x));
        let axis = d.axis;
        let mine: Vec<ParticleInit> = particles
            .iter()
            .filter(|q| d.mine(q.x[axis]))
            .cloned()
            .collect();
        let mut sim = Self::new(config, &mine);
        sim.r_max = r_max;
        sim.number_cells_for(&d);
        sim.decomp = Some(d);
        sim
    }

    /// With several processes, the cells are numbered with the cut axis slowest, so that
    /// the particles that other processes' ghosts reach are in a few chunks at either end
    /// (which the force entries' pool leaves out, `crate::entries`) instead of in every
    /// chunk; the order changes no result.
    fn number_cells_for(&mut self, d: &Decomposition) {
        self.neighbor.slowest_axis = (d.comm.size() > 1).then_some(d.axis);
    }

    /// The decomposition of a new or restored simulation: slabs along the longest
    /// non-periodic axis, cut at equal particle counts.
    fn initial_decomposition(
        config: &SimConfig,
        comm: CommRef,
        r_max: f64,
        xs: impl Iterator<Item = Vec3>,
    ) -> Decomposition {
        let dom = &config.domain;
        let axis = (0..3)
            .filter(|&a| !dom.periodic[a])
            .max_by(|&a, &b| {
                (dom.hi[a] - dom.lo[a])
                    .total_cmp(&(dom.hi[b] - dom.lo[b]))
                    .then(b.cmp(&a))
            })
            .expect("a domain decomposition needs a non-periodic axis");
        let mut d = Decomposition::new(comm, axis, (dom.lo[axis], dom.hi[axis]));
        let h = d.histogram(xs.map(|x| x[axis]), 4096);
        let halo = ghost_halo(r_max, FAST_SKINS * config.skin, config.neighbor_check);
        d.cuts = d.cuts_from_histogram(&h, Self::min_slab(halo));
        d
    }

    /// The thinnest slab for ghosts reaching `halo`: a little more (so ghosts come from
    /// neighbours only).
    fn min_slab(halo: f64) -> f64 {
        halo * 1.01
    }

    /// The rule that decides the rebuilds: the one configured, except that the relative
    /// rule's searches need one periodic image of a particle per face, so every periodic
    /// length must hold its ghosts' reach (else LAMMPS' rule, which needs one interaction
    /// range, decides, and the ghosts reach that far).
    fn rebuild_rule(&self) -> NeighborCheck {
        let dom = &self.config.domain;
        let relative = ghost_halo(self.r_max, self.config.skin, NeighborCheck::Relative);
        match self.config.neighbor_check {
            NeighborCheck::Relative
                if (0..3).all(|a| !dom.periodic[a] || dom.hi[a] - dom.lo[a] >= relative) =>
            {
                NeighborCheck::Relative
            }
            _ => NeighborCheck::Lammps,
        }
    }

    /// How far the ghosts reach ([`ghost_halo`] of the [`Simulation::rebuild_rule`] for
    /// the build's largest list skin `s_max`), with a margin against rounding.
    fn halo(&self) -> f64 {
        ghost_halo(self.r_max, self.s_max, self.rebuild_rule()) * (1.0 + 1e-9)
    }

    /// The list skin of a fast particle: [`FAST_SKINS`] skins under the relative rule when
    /// the ghosts' reach with it fits every periodic length, else the skin.
    fn fast_skin(&self) -> f64 {
        let dom = &self.config.domain;
        let fast = FAST_SKINS * self.config.skin;
        let halo = ghost_halo(self.r_max, fast, NeighborCheck::Relative);
        let fits = (0..3).all(|a| !dom.periodic[a] || dom.hi[a] - dom.lo[a] >= halo);
        if self.rebuild_rule() == NeighborCheck::Relative && fits {
            fast
        } else {
            self.config.skin
        }
    }

    /// After a restore whose lists are not rebuilt yet: whether slot `s` had the fast
    /// list skin at the saved build.
    fn saved_fast(&self, s: usize) -> Option<bool> {
        let id = self.particles.id[s];
        self.restored_fast
            .as_ref()
            .map(|ids| ids.binary_search(&id).is_ok())
    }

    /// Whether slot `s` gets the fast list skin at this build: from its velocity, or after
    /// a restore from the saved build's list.
    fn is_fast_slot(&self, s: usize) -> bool {
        let (p, c) = (&self.particles, &self.config);
        fast_slot(p, self.restored_fast.as_deref(), c.dt, c.skin, s)
    }

    /// The largest list skin of this build over all processes (before the ghosts are made);
    /// `forced`: the build was forced on some process (insertions, deletions, a request,
    /// a non-finite displacement), which lists every particle with the skin. A restore
    /// takes the saved build's skins.
    fn build_s_max(&self, forced: bool) -> f64 {
        let (skin, fast) = (self.config.skin, self.fast_skin());
        if fast == skin || (forced && self.restored_fast.is_none()) {
            return skin;
        }
        let any = match &self.restored_fast {
            // (the saved list is the whole state's, on every process)
            Some(ids) => !ids.is_empty(),
            None => {
                let mine = (0..self.particles.n_local).any(|s| self.is_fast_slot(s));
                match &self.decomp {
                    Some(d) => d.comm.any(mine),
                    None => mine,
                }
            }
        };
        if any {
            fast
        } else {
            skin
        }
    }

    /// The list skins of the locals and the list radii of all slots for this build (the
    /// ghosts in place; `s_max` set).
    fn list_skins(&mut self) {
        let (skin, n, slots) = (
            self.config.skin,
            self.particles.n_local,
            self.particles.n_slots(),
        );
        let fast = if self.s_max > skin {
            self.fast_skin()
        } else {
            skin
        };
        crate::shared::resize_roomy(&mut self.list_radius, slots, 0.0);
        crate::shared::resize_roomy(&mut self.skins, n, skin);
        let (lr, sk) = (
            SharedMut::new(&mut self.list_radius[..]),
            SharedMut::new(&mut self.skins[..]),
        );
        let (p, dt) = (&self.particles, self.config.dt);
        let saved = self.restored_fast.as_deref();
        let block = crate::neighbor::BLOCK;
        // per block of slots, the largest list radius (a maximum: the same in any order)
        crate::awake::map_into(slots.div_ceil(block), &mut self.block_max, 0.0, |b| {
            let r = b * block..((b + 1) * block).min(slots);
            // SAFETY: every block writes its own slots.
            let (lr, sk) = unsafe {
                (
                    lr.range(r.start, r.end),
                    sk.range(r.start.min(n), r.end.min(n)),
                )
            };
            let mut l_max: f64 = 0.0;
            for (k, s) in r.enumerate() {
                let si = if fast > skin && fast_slot(p, saved, dt, skin, s) {
                    fast
                } else {
                    skin
                };
                // (`r + 0` is `r`: the skin's particles keep their radius exactly)
                lr[k] = p.radius[s] + 0.5 * (si - skin);
                l_max = l_max.max(lr[k]);
                if s < n {
                    sk[k] = si;
                }
            }
            l_max
        });
        let l_max = self.block_max.iter().fold(0.0f64, |a, &b| a.max(b));
        self.l_max = l_max.max(self.r_max);
    }

    /// Restores a simulation saved by [`Simulation::state`] over the processes of `comm`
    /// (every process passes the whole state and keeps its slab).
    pub fn from_state_distributed(config: SimConfig, state: &EngineState, comm: CommRef) -> Self {
        if comm.size() == 1 {
            return Self::from_state(config, state);
        }
        let r_max = state.particles.iter().map(|q| q.radius).fold(0.0, f64::max);
        let d = Self::initial_decomposition(&config, comm, r_max, state.x_at_build.iter().copied());
        let axis = d.axis;
        let nw = config.domain.walls.len();
        let keep: Vec<bool> = state.x_at_build.iter().map(|x| d.mine(x[axis])).collect();
        let pick = |k: usize| keep[k];
        let sub = EngineState {
            step: state.step,
            particles: (0..keep.len())
                .filter(|&k| pick(k))
                .map(|k| state.particles[k].clone())
                .collect(),
            force_torque: (0..keep.len())
                .filter(|&k| pick(k))
                .map(|k| state.force_torque[k])
                .collect(),
            x_at_build: (0..keep.len())
                .filter(|&k| pick(k))
                .map(|k| state.x_at_build[k])
                .collect(),
            wall_history: (0..keep.len())
                .filter(|&k| pick(k))
                .flat_map(|k| state.wall_history[k * nw..(k + 1) * nw].to_vec())
                .collect(),
            pair_history: (0..keep.len())
                .filter(|&k| pick(k))
                .map(|k| state.pair_history[k].clone())
                .collect(),
            counters: state.counters,
            builds: state.builds,
            fast: (0..keep.len())
                .filter(|&k| pick(k) && k < state.fast.len())
                .map(|k| state.fast[k])
                .collect(),
        };
        let mut sim = Self::from_state(config, &sub);
        sim.r_max = r_max;
        // (the ghosts' list skins too: every process has the whole state)
        sim.restored_fast = Some(fast_ids(state));
        // rows owned by particles elsewhere: needed by the ghost owners of this slab
        for (k, row) in state.pair_history.iter().enumerate() {
            if !keep[k] {
                for &(q, h) in row {
                    sim.neighbor.hand_over(state.particles[k].id, q, h);
                }
            }
        }
        sim.number_cells_for(&d);
        sim.decomp = Some(d);
        sim
    }

    /// Restores a simulation saved by [`Simulation::state`]. The next step continues
    /// bit for bit as the saved run would have.
    pub fn from_state(config: SimConfig, state: &EngineState) -> Self {
        let mut sim = Simulation::new(config, &state.particles);
        let w = sim.particles.n_walls;
        assert_eq!(
            state.wall_history.len(),
            state.particles.len() * w,
            "wall history size"
        );
        for (k, (f, t)) in state.force_torque.iter().enumerate() {
            sim.particles.force[k] = *f;
            sim.particles.torque[k] = *t;
        }
        sim.particles.x_at_build.clone_from(&state.x_at_build);
        sim.particles.wall_history.clone_from(&state.wall_history);
        sim.neighbor
            .install_history_rows(&mut sim.particles, &state.pair_history);
        sim.neighbor.builds = state.builds;
        sim.step = state.step;
        sim.counters = state.counters;
        sim.restored = true;
        sim.restored_fast = Some(fast_ids(state));
        sim
    }

    /// The state to save in a checkpoint. Call between steps.
    pub fn state(&self) -> EngineState {
        assert!(
            self.pending_insert.is_empty() && self.pending_delete.is_empty(),
            "state() with pending changes"
        );
        let mine = self.local_state();
        let Some(d) = &self.decomp else {
            return mine;
        };
        // every process gets the whole state, in id order
        let nw = self.particles.n_walls;
        let all = d.comm.all_gather(&encode_state(&mine, nw));
        let mut parts: Vec<EngineState> = all.iter().map(|b| decode_state(b, nw, &mine)).collect();
        let mut whole = mine.clone_header();
        let mut order: Vec<(u64, usize, usize)> = Vec::new();
        for (r, st) in parts.iter().enumerate() {
            order.extend(st.particles.iter().enumerate().map(|(k, q)| (q.id, r, k)));
        }
        order.sort_unstable();
        for (_, r, k) in order {
            let st = &mut parts[r];
            whole.particles.push(st.particles[k].clone());
            whole.force_torque.push(st.force_torque[k]);
            whole.x_at_build.push(st.x_at_build[k]);
            whole
                .wall_history
                .extend_from_slice(&st.wall_history[k * nw..(k + 1) * nw]);
            whole
                .pair_history
                .push(std::mem::take(&mut st.pair_history[k]));
            whole.fast.push(st.fast[k]);
        }
        whole
    }

    /// This process's part of the state, particles in id order.
    fn local_state(&self) -> EngineState {
        let n = self.particles.n_local;
        let p = &self.particles;
        let nw = p.n_walls;
        let rows = if self.ready {
            self.neighbor.history_rows(n)
        } else {
            vec![Vec::new(); n]
        };
        let order = self.slots_by_id();
        EngineState {
            step: self.step,
            particles: order.iter().map(|&s| p.get(s as usize)).collect(),
            force_torque: order
                .iter()
                .map(|&s| (p.force[s as usize], p.torque[s as usize]))
                .collect(),
            x_at_build: order.iter().map(|&s| p.x_at_build[s as usize]).collect(),
            wall_history: order
                .iter()
                .flat_map(|&s| {
                    p.wall_history[s as usize * nw..(s as usize + 1) * nw]
                        .iter()
                        .copied()
                })
                .collect(),
            pair_history: order.iter().map(|&s| rows[s as usize].clone()).collect(),
            counters: self.counters,
            builds: self.neighbor.builds,
            // (a restored simulation whose lists are not rebuilt yet keeps the saved list)
            fast: order
                .iter()
                .map(|&s| {
                    let s = s as usize;
                    self.saved_fast(s)
                        .unwrap_or_else(|| self.skins.get(s).is_some_and(|&k| k > self.config.skin))
                })
                .collect(),
        }
    }

    /// Simulated time `step * dt`.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.config.dt
    }

    /// Queues a particle for insertion at the next neighbour build (the next step).
    pub fn insert(&mut self, p: ParticleInit) {
        self.r_max = self.r_max.max(p.radius);
        self.pending_insert.push(p);
    }

    /// Queues the deletion of particle `id` at the next neighbour build.
    pub fn delete(&mut self, id: u64) {
        self.pending_delete.push(id);
    }

    /// Particles waiting to be inserted.
    pub fn pending_insertions(&self) -> &[ParticleInit] {
        &self.pending_insert
    }

    /// Largest radius seen.
    pub fn r_max(&self) -> f64 {
        self.r_max
    }

    /// Builds lists and evaluates forces without touching histories (LAMMPS `setup`).
    /// Called by the first [`Simulation::step`] if not called before.
    pub fn setup(&mut self) {
        let t0 = Instant::now();
        if self.restored {
            self.rebuild_lists_as_saved();
            self.timers.lap(Phase::Neighbor, t0);
            // forces were restored from the checkpoint
            self.ready = true;
            self.restored = false;
            return;
        }
        self.rebuild(false);
        let t1 = self.timers.lap(Phase::Neighbor, t0);
        self.compute_forces(false, false, false, t1);
        self.ready = true;
    }

    /// Whether every force evaluation keeps each pair's force for
    /// [`Simulation::contacts`] (the default). With `false`, a system with many chunks
    /// of particles lets the pairs' force entries live in a small pool that its sums
    /// clear and reuse (less memory traffic, the same bits; `crate::entries`), and a
    /// caller that wants the contacts after a step asks for them before it with
    /// [`Simulation::keep_pair_forces_once`].
    pub fn set_keep_pair_forces(&mut self, keep: bool) {
        self.keep_pair_forces = keep;
    }

    /// Slots of the force entries' pool (0, the default: a quarter of the locals' chunks
    /// of [`CHUNK`], 8 to 64), a knob for tuning and tests; the pool is used where the
    /// locals have at least twice as many chunks as it has slots and its slots hold at
    /// most half the lists' entries.
    pub fn set_entry_pool_slots(&mut self, slots: usize) {
        self.entry_pool.want_slots = slots;
    }

    /// The next force evaluation keeps each pair's force for [`Simulation::contacts`].
    pub fn keep_pair_forces_once(&mut self) {
        self.keep_once = true;
    }

    /// Whether the last force evaluation kept each pair's force (see
    /// [`Simulation::set_keep_pair_forces`]).
    pub fn pair_forces_kept(&self) -> bool {
        !self.entry_pool.active()
    }

    /// Force evaluations whose entries used the pool (see
    /// [`Simulation::set_keep_pair_forces`]), chunks of particles that got a slot of it
    /// in those, and chunks that found none free (and used the lists' layout).
    pub fn entry_pool_counts(&self) -> [u64; 3] {
        self.entry_pool.counts()
    }

    /// Advances one step.
    pub fn step(&mut self) {
        self.advance(false);
    }

    /// Advances one step; with `then`, the end of its force computation also makes the
    /// next step's initial integration, chunk by chunk while the chunk's forces and
    /// velocities are in the caches (the same operations on every particle, so the same
    /// bits as two separate loops). Nothing may read or change the state before that next
    /// step, which [`Simulation::run`] guarantees.
    fn advance(&mut self, then: bool) {
        if !self.ready {
            self.setup();
        }
        let t0 = Instant::now();
        let (moved, speed2) = if std::mem::take(&mut self.pre_integrated) {
            self.largest_moved()
        } else {
            self.initial_integrate()
        };
        let t1 = self.timers.lap(Phase::Integrate, t0);
        let forced = !self.pending_insert.is_empty()
            || !self.pending_delete.is_empty()
            || std::mem::take(&mut self.rebuild_requested);
        // one collective: the largest displacement anywhere, infinite when any process
        // must rebuild for another reason
        let mut moved = if forced { f64::INFINITY } else { moved };
        let mut speed2 = speed2;
        if let Some(d) = &mut self.decomp {
            let c = Instant::now();
            let mut both = [moved, speed2];
            d.comm.max_f64s(&mut both);
            [moved, speed2] = both;
            d.comm_seconds += c.elapsed().as_secs_f64();
        }
        // (the drift's bound for the checks: each step moves a particle by its speed
        // times dt, the sums rounded to within ulps of coordinates twice the box's)
        let dom = &self.config.domain;
        let extent = (0..3).fold(0.0f64, |e, a| e.max(dom.lo[a].abs()).max(dom.hi[a].abs()));
        self.skin_check
            .drift_by(speed2.sqrt() * self.config.dt * (1.0 + 1e-9) + 16.0 * f64::EPSILON * extent);
        // (displacements in units of each particle's own list skin: a quarter is half of it)
        let mut want = moved > 0.25;
        let mut t1 = t1;
        let mut ghosts_moved = false;
        if want && moved.is_finite() && self.rebuild_rule() == NeighborCheck::Relative {
            // (the check searches the ghosts at their positions now)
            self.move_ghosts();
            ghosts_moved = true;
            t1 = self.timers.lap(Phase::Other, t1);
            self.take_comm_time(Phase::Other);
            let n = self.particles.n_local;
            let (p, nl) = (&self.particles, &self.neighbor);
            let comm = self.decomp.as_ref().map(|d| &*d.comm);
            let (l_max, skins) = (self.l_max, &self.skins);
            let search = |i: usize, reach: f64, out: &mut Vec<u32>| {
                nl.unlisted_near(p, i, l_max, reach, skins[i], out)
            };
            let clearance = |i: usize, slots: &[u32]| nl.clearance(p, i, slots);
            let chunk_moved = &self.chunk_moved[..n.div_ceil(CHUNK)];
            want = !self.skin_check.lists_hold(
                &p.x[..n],
                &p.x_at_build[..n],
                &self.movers[..n],
                chunk_moved,
                moved,
                &self.skins[..n],
                self.s_max,
                comm,
                &search,
                &clearance,
            );
            t1 = self.timers.lap(Phase::Neighbor, t1);
            self.take_comm_time(Phase::Neighbor);
        }
        let t2 = if want {
            // a build forced on any process lists every particle with the skin: the next
            // forced one may come before long-lived lists would pay for their pairs (a pour
            // inserts every few steps)
            self.rebuild(!moved.is_finite());
            let t = self.timers.lap(Phase::Neighbor, t1);
            self.take_comm_time(Phase::Neighbor);
            t
        } else {
            if !ghosts_moved {
                self.move_ghosts();
            }
            let t = self.timers.lap(Phase::Other, t1);
            self.take_comm_time(Phase::Other);
            t
        };
        let t4 = self.compute_forces(true, true, then, t2);
        self.pre_integrated = then;
        if self.decomp.is_some() {
            self.globalize_stats();
            self.timers.lap(Phase::Comm, t4);
        }
        self.step += 1;
    }

    /// Copies the locals' positions and velocities to their ghosts (from other processes
    /// too).
    fn move_ghosts(&mut self) {
        if let Some(d) = &mut self.decomp {
            d.update_ghosts(&mut self.particles);
        }
        self.particles.update_ghosts();
    }

    /// Moves the decomposition's communication time out of `phase`, which contained it.
    fn take_comm_time(&mut self, phase: Phase) {
        if let Some(d) = &mut self.decomp {
            let c = std::mem::take(&mut d.comm_seconds);
            self.timers.comm += c;
            match phase {
                Phase::Neighbor => self.timers.neighbor -= c,
                _ => self.timers.other -= c,
            }
        }
    }

    /// Makes the diagnostics of the last evaluation those of the whole simulation.
    fn globalize_stats(&mut self) {
        let d = self.decomp.as_ref().expect("decomposed");
        // (five numbers a rank, into a buffer kept between steps: nothing allocated)
        const LEN: usize = 40;
        let mut mine = [0u8; LEN];
        for (k, v) in [
            self.stats.max_overlap_fraction.to_bits(),
            self.stats.max_overlap_ids.0,
            self.stats.max_overlap_ids.1,
            self.stats.nonfinite.unwrap_or(u64::MAX),
            self.stats.contacts as u64,
        ]
        .into_iter()
        .enumerate()
        {
            mine[8 * k..8 * k + 8].copy_from_slice(&v.to_le_bytes());
        }
        let all = &mut self.stats_gathered;
        all.resize(LEN * d.comm.size(), 0);
        d.comm.all_gather_fixed(&mine, all);
        let mut st = StepStats::none();
        let mut bad = None;
        for b in all.chunks_exact(LEN) {
            let mut r = Reader::new(b);
            let (frac, a, c, nf, n) = (r.f64(), r.u64(), r.u64(), r.u64(), r.u64());
            worse_overlap(&mut st, frac, (a, c));
            if nf != u64::MAX {
                bad = min_id(bad, Some(nf));
            }
            st.contacts += n as usize;
        }
        st.nonfinite = bad;
        self.stats = st;
    }

    /// Runs `n` steps (the same bits as `n` calls of [`Simulation::step`]; each step but
    /// the last makes the next one's initial integration at its end).
    pub fn run(&mut self, n: u64) {
        let _awake = crate::awake::KeepAwake::new();
        for k in 0..n {
            self.advance(k + 1 < n);
        }
    }

    /// The blow-up detected in the last force evaluation, if any.
    pub fn blow_up(&self) -> Option<BlowUp> {
        if let Some(id) = self.stats.nonfinite {
            return Some(BlowUp {
                step: self.step,
                ids: vec![id],
                cause: "non-finite position, velocity or force".into(),
            });
        }
        // written so that a NaN overlap counts as a blow-up
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let too_deep = !(self.stats.max_overlap_fraction <= self.config.max_overlap_fraction);
        if too_deep {
            let (a, b) = self.stats.max_overlap_ids;
            let ids = if b == u64::MAX { vec![a] } else { vec![a, b] };
            return Some(BlowUp {
                step: self.step,
                ids,
                cause: format!(
                    "overlap of {:.3} diameters (limit {}){}",
                    self.stats.max_overlap_fraction,
                    self.config.max_overlap_fraction,
                    if b == u64::MAX { " with a wall" } else { "" }
                ),
            });
        }
        None
    }

    /// The largest displacement since the last build over the chunks of the last initial
    /// integration (`chunk_moved`), squared and in units of each particle's list skin, and
    /// the largest squared speed of its drift.
    fn largest_moved(&self) -> (f64, f64) {
        let n = self.particles.n_local;
        self.chunk_moved[..n.div_ceil(CHUNK)]
            .iter()
            .fold((0.0, 0.0), |a, m| (a.0.max(m.norm), a.1.max(m.speed2)))
    }

    /// Half-kick and drift of the locals; returns [`Simulation::largest_moved`].
    fn initial_integrate(&mut self) -> (f64, f64) {
        let dt = self.config.dt;
        let n = self.particles.n_local;
        let p = &mut self.particles;
        let (kick, frozen, f, t, xb) = (&self.kick, &p.frozen, &p.force, &p.torque, &p.x_at_build);
        let (xs, vs, ws) = (
            SharedMut::new(&mut p.x[..n]),
            SharedMut::new(&mut p.v[..n]),
            SharedMut::new(&mut p.omega[..n]),
        );
        let nchunks = n.div_ceil(CHUNK);
        crate::shared::resize_roomy(&mut self.movers, n, 0);
        let movers = SharedMut::new(&mut self.movers[..n]);
        crate::awake::map_into(nchunks, &mut self.chunk_moved, ChunkMoved::default(), |c| {
            let r = chunk(c, n);
            // SAFETY: chunk c's own particles.
            let (x, v, w, m) = unsafe {
                (
                    xs.range(r.start, r.end),
                    vs.range(r.start, r.end),
                    ws.range(r.start, r.end),
                    movers.range(r.start, r.end),
                )
            };
            let mut own = Integrand {
                kick: &kick[r.clone()],
                frozen: &frozen[r.clone()],
                f: &f[r.clone()],
                t: &t[r.clone()],
                xb: &xb[r],
                // (the ids are read only with the final kick)
                id: &[],
                x,
                v,
                w,
            };
            initial_integrate_chunk(dt, &mut own, m)
        });
        self.largest_moved()
    }

    /// Wraps, deletes, inserts, sorts, builds ghosts and lists (`forced`: see
    /// [`Simulation::build_s_max`]).
    fn rebuild(&mut self, forced: bool) {
        // (a restored simulation builds its first lists in rebuild_lists_as_saved, from the
        // histories it installed; every build here retires the rows of the one before)
        self.neighbor.retire_rows(&mut self.particles);
        let p = &mut self.particles;
        let ghosts = p.n_slots() - p.n_local;
        p.clear_ghosts();
        // (room for a quarter more ghosts than the last build had: their number follows
        // the flow near the periodic faces, and a new most should not allocate in the
        // step loop)
        p.reserve(ghosts + ghosts / 4 + 64);
        let dom = &self.config.domain;
        let n = p.n_local;
        {
            let xs = SharedMut::new(&mut p.x[..n]);
            crate::awake::for_each_block(n, crate::neighbor::BLOCK, |r| {
                // SAFETY: every block writes its own locals.
                for x in unsafe { xs.range(r.start, r.end) } {
                    dom.wrap(x);
                }
            });
        }
        // outflow regions and requested deletions
        let (mut out_n, mut del_n) = (0u64, 0u64);
        // masses summed in id order, so the total depends neither on the array order nor
        // on the number of processes
        let mut gone = std::mem::take(&mut self.gone);
        gone.clear();
        if !dom.outflow.is_empty() || !self.pending_delete.is_empty() {
            self.pending_delete.sort_unstable();
            let pending = &self.pending_delete;
            let (xs, ids, ms) = (&p.x, &p.id, &p.mass);
            let mut keep = std::mem::take(&mut self.keep);
            keep.clear();
            keep.extend((0..p.n_local).map(|s| {
                if pending.binary_search(&ids[s]).is_ok() {
                    del_n += 1;
                    false
                } else if dom.outflow.iter().any(|o| o.contains(xs[s])) {
                    out_n += 1;
                    gone.push((ids[s], ms[s]));
                    false
                } else {
                    true
                }
            }));
            if out_n + del_n > 0 {
                p.retain(|s| keep[s]);
            }
            self.keep = keep;
            self.pending_delete.clear();
        }
        if let Some(d) = &mut self.decomp {
            // (into the decomposition's kept buffers: nothing allocated once they have room)
            let w = &mut d.gather_out;
            w.0.clear();
            w.u64(del_n);
            for &(id, m) in &gone {
                w.u64(id);
                w.f64(m);
            }
            d.comm.all_gather_into(&d.gather_out.0, &mut d.received);
            gone.clear();
            del_n = 0;
            for k in 0..d.received.ranks() {
                let mut r = Reader::new(d.received.from(k));
                del_n += r.u64();
                while !r.done() {
                    gone.push((r.u64(), r.f64()));
                }
            }
            out_n = gone.len() as u64;
        }
        if out_n + del_n > 0 {
            gone.sort_unstable_by_key(|g| g.0);
            let mut out_m = 0.0;
            for (_, m) in &gone {
                out_m += m;
            }
            self.counters.outflow += out_n;
            self.counters.outflow_mass += out_m;
            self.counters.deleted += del_n;
        }
        self.gone = gone;
        // every process queues the same insertions; each keeps those in its slab
        for q in self.pending_insert.drain(..) {
            self.counters.inserted += 1;
            self.counters.inserted_mass += q.mass;
            if self.decomp.as_ref().is_none_or(|d| d.mine(q.x[d.axis])) {
                p.push(&q);
            }
        }
        // the list skins of this build set how far the ghosts reach; the slabs hold the
        // reach of the largest skin any build may choose (ghosts come from neighbours only)
        self.s_max = self.build_s_max(forced);
        let halo = self.halo();
        let widest = ghost_halo(self.r_max, self.fast_skin(), self.rebuild_rule()) * (1.0 + 1e-9);
        let p = &mut self.particles;
        let dom = &self.config.domain;
        let cutoff = 2.0 * self.r_max + self.config.skin;
        if let Some(d) = &mut self.decomp {
            #[allow(clippy::manual_is_multiple_of)]
            if self.neighbor.builds % d.balance_every == 0 {
                let min_width = Self::min_slab(widest);
                match self.config.balance {
                    crate::decomp::Balance::Count => d.balance(p, min_width),
                    crate::decomp::Balance::Time => {
                        balance_by_time(d, p, &self.chunk_ns, self.timed_locals, min_width)
                    }
                }
            }
            d.migrate(p, &mut self.neighbor);
        }
        for t in &self.chunk_ns {
            t.store(0, std::sync::atomic::Ordering::Relaxed);
        }
        #[allow(clippy::manual_is_multiple_of)] // u64::is_multiple_of is newer than rust-version
        let sort_now =
            self.config.sort_every > 0 && self.neighbor.builds % self.config.sort_every == 0;
        if sort_now {
            self.neighbor.spatial_order(p, cutoff, &mut self.order);
            p.permute(&self.order, &mut self.scratch);
        }
        let made = Instant::now();
        if let Some(d) = &mut self.decomp {
            d.exchange_ghosts(p, halo);
        }
        build_periodic_ghosts(p, dom.lo, dom.hi, dom.periodic, halo);
        self.neighbor.build_seconds[5] += made.elapsed().as_secs_f64();
        self.list_skins();
        let p = &mut self.particles;
        self.neighbor.build(
            p,
            &self.list_radius,
            self.l_max,
            self.config.contacts.n_types,
        );
        let n = p.n_local;
        p.x_at_build[..n].copy_from_slice(&p.x[..n]);
        self.skin_check.at_build(n);
        self.find_near_walls();
        self.refresh_kick();
    }

    /// The near list of the walls (`near_walls`) from the positions at the build: every
    /// local within its radius and two skins of a wall (or at a NaN distance; frozen ones
    /// too, skipped while frozen). Under either rebuild rule every displacement stays below
    /// two skins ([`FAR_SKINS`]) until the next build, so the others cannot touch a wall
    /// before it.
    fn find_near_walls(&mut self) {
        let p = &self.particles;
        let n = p.n_local;
        let walls = &self.config.domain.walls;
        let skins = &self.skins;
        let blocks = n.div_ceil(crate::neighbor::BLOCK);
        if self.near_parts.len() < blocks {
            self.near_parts.resize_with(blocks, Vec::new);
        }
        crate::awake::for_each_mut(&mut self.near_parts[..blocks], |b, out| {
            out.clear();
            let r = b * crate::neighbor::BLOCK..((b + 1) * crate::neighbor::BLOCK).min(n);
            // (room for the whole block once: the near particles of a block change as the
            // heap flows, and a part that grew in steps would allocate in the step loop)
            out.reserve(r.len());
            for k in r {
                let x = p.x_at_build[k];
                let reach = FAR_SKINS * skins[k];
                let far = |w: &crate::wall::Wall| w.distance(x).abs() > p.radius[k] + reach;
                if !walls.iter().all(far) {
                    out.push(k as u32);
                }
            }
        });
        self.near_walls.clear();
        for part in &self.near_parts[..blocks] {
            self.near_walls.extend_from_slice(part);
        }
        self.near_walls_for.clone_from(walls);
    }

    fn refresh_kick(&mut self) {
        let dtf = 0.5 * self.config.dt;
        // LAMMPS fix_nve_sphere.cpp: dtfrotate = dtf / inertia with inertia = 0.4
        let dtfrotate = dtf / 0.4;
        let (p, skins) = (&self.particles, &self.skins);
        crate::shared::resize_roomy(&mut self.kick, p.n_local, Kick::default());
        let kick = SharedMut::new(&mut self.kick);
        crate::awake::for_each_block(p.n_local, crate::neighbor::BLOCK, |r| {
            // SAFETY: every block writes its own locals.
            let out = unsafe { kick.range(r.start, r.end) };
            for (i, k) in r.zip(out) {
                *k = Kick {
                    linear: dtf / p.mass[i],
                    angular: dtfrotate / (p.radius[i] * p.radius[i] * p.mass[i]),
                    inv_skin_sq: 1.0 / (skins[i] * skins[i]),
                }
            }
        });
    }

    /// Rebuilds ghosts and lists from the positions of the last build (restore): the
    /// lists are then those the saved run had, and nothing in the state changes.
    fn rebuild_lists_as_saved(&mut self) {
        // (the list skins of the saved build, from its list of fast particles)
        assert!(
            self.restored_fast.is_some(),
            "restored without the saved skins"
        );
        self.s_max = self.build_s_max(false);
        let halo = self.halo();
        let p = &mut self.particles;
        p.clear_ghosts();
        let n = p.n_local;
        let current = p.x[..n].to_vec();
        p.x[..n].copy_from_slice(&p.x_at_build[..n]);
        let dom = &self.config.domain;
        if let Some(d) = &mut self.decomp {
            d.exchange_ghosts(p, halo);
        }
        build_periodic_ghosts(p, dom.lo, dom.hi, dom.periodic, halo);
        self.list_skins();
        self.restored_fast = None;
        let p = &mut self.particles;
        self.neighbor.build(
            p,
            &self.list_radius,
            self.l_max,
            self.config.contacts.n_types,
        );
        self.neighbor.builds -= 1;
        p.x[..n].copy_from_slice(&current);
        if let Some(d) = &mut self.decomp {
            d.update_ghosts(p);
        }
        p.update_ghosts();
        self.skin_check.at_build(n);
        self.find_near_walls();
        self.refresh_kick();
    }

    /// Pair forces, the per-particle sum, gravity, walls, freezing; with `finish` the
    /// second half-kick, and with `then` too the next step's initial integration (see
    /// [`Simulation::advance`]). Returns the time at which it finished.
    fn compute_forces(&mut self, update: bool, finish: bool, then: bool, t0: Instant) -> Instant {
        let dt = self.config.dt;
        let table = &self.config.contacts;
        let n = self.particles.n_local;
        // owner rows: the locals, and ghosts from other processes (rows of their pairs
        // with higher-id locals); the images of locals own nothing
        let n_rows = if self.neighbor.pair_start.len() > n + 1
            && self.neighbor.pair_start[self.neighbor.pair_start.len() - 1]
                > self.neighbor.pair_start[n]
        {
            self.neighbor.pair_start.len() - 1
        } else {
            n
        };
        // chunks of owner rows: the locals, then (after a chunk boundary at n) the ghost
        // owners, whose contacts are counted by the process that owns them
        self.chunk_bounds.clear();
        self.chunk_bounds.extend((0..n).step_by(CHUNK));
        let n_local_chunks = self.chunk_bounds.len();
        self.chunk_bounds.extend((n..n_rows).step_by(CHUNK));
        self.chunk_bounds.push(n_rows);
        let nchunks = self.chunk_bounds.len() - 1;
        self.chunk_stats.resize(nchunks, StepStats::default());
        // the kernels' time per chunk, for slabs balanced by time only
        let timing = self.decomp.is_some() && self.config.balance == crate::decomp::Balance::Time;
        if timing && self.chunk_ns.len() < nchunks {
            // (ahead of need, as the lists' buffers)
            self.chunk_ns
                .resize_with(nchunks + nchunks / 8 + 1, Default::default);
        }
        self.timed_locals = n;
        let chunk_ns = timing.then_some(&self.chunk_ns[..]);
        self.gather_deps.refresh(
            &self.neighbor,
            &self.particles,
            &self.chunk_bounds,
            n_local_chunks,
        );
        let deps = &self.gather_deps;
        deps.arm();
        self.entry_pool.refresh(
            &mut self.neighbor,
            n,
            self.particles.x.len(),
            &self.gather_deps.writes[..nchunks],
            n_local_chunks,
        );
        let pool_loop = !self.keep_pair_forces && !std::mem::take(&mut self.keep_once);
        self.entry_pool.arm(pool_loop);
        let pool = &self.entry_pool;
        self.tally.fit(rayon::current_num_threads());
        let tally = &self.tally;
        let loop_start = Instant::now();
        let nl = &mut self.neighbor;
        let p = &mut self.particles;
        // 1. pairs, by owner rows: the owner's sum over its higher-id partners, and each
        //    pair's force written where its partner will read it
        {
            let rows = Rows {
                pair_start: &nl.pair_start,
                partner: &nl.partner,
                partner_image: &nl.partner_image,
                partner_id: &nl.partner_id,
                meff: &nl.meff,
                law: &nl.law,
                partner_pos: &nl.partner_pos,
                owner: &nl.owner,
                cut_sq: &nl.cut_sq,
                ghost: &nl.ghost,
                shift_code: &nl.shift_code,
                shift_table: &nl.shift_table,
                entry_off: pool.offsets(),
            };
            let history = SharedMut::new(&mut nl.history);
            let live = SharedMut::new(&mut nl.pair_live);
            let lower = SharedMut::new(&mut nl.lower_force);
            let force = SharedMut::new(&mut p.force[..n_rows]);
            let torque = SharedMut::new(&mut p.torque[..n_rows]);
            let state = KernelView {
                x: &p.x,
                radius: &p.radius,
                v: &p.v,
                omega: &p.omega,
                shift: &p.shift,
                id: &p.id,
            };
            let bounds = &self.chunk_bounds;
            let zeroed = std::mem::take(&mut self.sums_zeroed);
            // every thread's store is made room for the largest chunk (so that it grows
            // with the lists' largest chunk, not chunk after chunk as threads meet them)
            let most = bounds
                .windows(2)
                .map(|b| rows.pair_start[b[1]] - rows.pair_start[b[0]])
                .max()
                .unwrap_or(0) as usize;
            // slots `r` of a chunk of locals whose entries are all written: adds the
            // entries to their sums
            let gather = |r: std::ops::Range<usize>| {
                // (the entries' place in this loop: the lists' layout shifted by the
                // chunk's offset, see `crate::entries`)
                let b = r.start / CHUNK;
                let o = pool.offset(b);
                // SAFETY: the chunk's kernels are all done (its own among them), and only
                // this thread got these slots (from `completed_by` or `take_tail`);
                // nothing else touches their forces until the loop below, nor their
                // entries (a slot of the pool is another chunk's only once returned).
                let (fb, tb, lb) = unsafe {
                    let (fs, ps) = (&nl.full_start, &nl.pair_start);
                    (
                        force.range(r.start, r.end),
                        torque.range(r.start, r.end),
                        lower.range(
                            (fs[r.start] - ps[r.start]) as usize + o,
                            (fs[r.end] - ps[r.end]) as usize + o,
                        ),
                    )
                };
                gather_chunk(
                    r.start,
                    &nl.full_start,
                    &nl.pair_start,
                    lb,
                    &p.radius,
                    fb,
                    tb,
                );
                if o != 0 {
                    // a slot of the pool: zero again for its next chunk (a pair that is
                    // apart leaves its entry alone), and returned once the whole chunk is
                    // read
                    lb.fill(PairForce::default());
                    if r == chunk(b, n) {
                        pool.release(b);
                    }
                }
            };
            // a part of the sums handed out by the last chunk, if any is left
            let gather_part = || match deps.take_tail() {
                Some((b, part)) => {
                    let r = chunk(b, n);
                    let size = CHUNK / GATHER_PARTS;
                    let start = (r.start + part * size).min(r.end);
                    gather(start..(start + size).min(r.end));
                    true
                }
                None => false,
            };
            // the kernels of owner rows `first..last` of chunk `c` (the whole chunk or a
            // part of it) and their statistics
            let kernels = |c: usize, first: usize, last: usize| {
                let (ps, pe) = (
                    rows.pair_start[first] as usize,
                    rows.pair_start[last] as usize,
                );
                // SAFETY: the chunks (and a chunk's parts) cover disjoint owner ranges; the
                // pairs of a range's rows belong to it only, and every pair writes its own
                // entry of `lower` (partner positions are distinct).
                let (fc, tc) = unsafe { (force.range(first, last), torque.range(first, last)) };
                let (hist, live) = unsafe { (history.range(ps, pe), live.range(ps, pe)) };
                // the places of the entries this range writes, decided before any is
                if pool.active() {
                    for &b in &deps.writes[c] {
                        pool.locate(b as usize);
                    }
                }
                // the range's touching pairs in this thread's store (room for its pairs and
                // four spare entries), which stays in the caches from pass 1 to pass 2
                let st = TOUCHING.with(|store| {
                    let mut store = store.borrow_mut();
                    store.make_room(most + 4);
                    let mut touching = store.window(pe - ps + 4);
                    // SAFETY: as above.
                    unsafe {
                        pair_rows_chunk(
                            &state,
                            table,
                            &rows,
                            first,
                            hist,
                            live,
                            &lower,
                            fc,
                            tc,
                            &mut touching,
                            update,
                            dt,
                            zeroed && c < n_local_chunks,
                        )
                    }
                });
                (st, (pe - ps) as u64)
            };
            // chunk c's kernels all done: the sums over lower partners of the chunks whose
            // entries are complete now (this chunk's rows written, and every other chunk
            // writing there done), made while those entries are still in the caches; after
            // the last kernels of the loop's last chunk taken (`split`, whose worker would
            // make several sums alone while the others wait), handed out in parts to
            // whoever is free
            let kernels_done = |c: usize, split: bool| {
                if split {
                    deps.hand_out(deps.completed_by(c));
                    while gather_part() {}
                } else {
                    for b in deps.completed_by(c) {
                        gather(chunk(b, n));
                    }
                }
            };
            // the kernels of rows `first..last` of chunk `c`, then `then` (the sums they
            // complete), timed into this worker's tally
            let timed = |c: usize, first: usize, last: usize, then: &dyn Fn(&StepStats)| {
                let began = Instant::now();
                let (st, pairs) = kernels(c, first, last);
                let kernel_done = Instant::now();
                if let Some(t) = chunk_ns {
                    let ns = (kernel_done - began).as_nanos() as u64;
                    t[c].fetch_add(ns, std::sync::atomic::Ordering::Relaxed);
                }
                then(&st);
                tally.slot().add(
                    pairs,
                    st.contacts as u64,
                    (kernel_done - began).as_nanos() as u64,
                    began.elapsed().as_nanos() as u64,
                );
                st
            };
            // a part of the rows of the last chunk taken, if any is left
            let kernel_part = || {
                let Some((c, k)) = deps.split.take() else {
                    return false;
                };
                let (first, last) = (bounds[c], bounds[c + 1]);
                let at = |k: usize| first + (last - first) * k / KERNEL_PARTS;
                timed(c, at(k), at(k + 1), &|st| {
                    deps.split.merge(st);
                    if deps.split.part_done() {
                        kernels_done(c, true);
                    }
                });
                true
            };
            let tail = || {
                if kernel_part() {
                    return true;
                }
                let began = Instant::now();
                let did = gather_part();
                if did {
                    tally.slot().add(0, 0, 0, began.elapsed().as_nanos() as u64);
                }
                did
            };
            crate::awake::for_each_mut_tail(
                &mut self.chunk_stats[..nchunks],
                |c, st| {
                    if crate::awake::is_last_taken() {
                        // the last chunk taken: its rows in parts, shared with whoever is
                        // free (the others would wait for its worker); its statistics come
                        // from the parts' after the loop
                        deps.split.offer(c);
                        while kernel_part() {}
                        return;
                    }
                    *st = timed(c, bounds[c], bounds[c + 1], &|_| kernels_done(c, false));
                },
                tail,
            );
        }
        self.entry_pool.close();
        if let Some((c, st)) = self.gather_deps.split.result() {
            self.chunk_stats[c] = st;
        }
        debug_assert!(self.gather_deps.take_tail().is_none());
        let loop_ns = loop_start.elapsed().as_nanos() as u64;
        self.tally.add_loop(loop_ns);
        let mut stats = StepStats::none();
        for (c, s) in self.chunk_stats[..nchunks].iter().enumerate() {
            if c < n_local_chunks {
                stats.contacts += s.contacts;
            }
            worse_overlap(&mut stats, s.max_overlap_fraction, s.max_overlap_ids);
        }
        let t1 = self.timers.lap(Phase::Pair, t0);
        // 2. per chunk of locals (whose sums over lower partners the pair loop made), each
        //    particle in turn: gravity, the walls (in order), freezing and, when `finish`,
        //    the second half of the step's velocity update (with `then` also the next
        //    step's first half and drift): one loop, so that a chunk's forces and
        //    velocities stay in the caches from one part to the next (every part works on
        //    each particle alone, so the bits are those of separate loops)
        let walls = &self.config.domain.walls;
        let nw = walls.len();
        let g = self.config.gravity;
        crate::shared::resize_roomy(&mut self.wall_force, n * nw, ZERO);
        let wall_history = SharedMut::new(&mut p.wall_history[..n * nw]);
        let wall_force = SharedMut::new(&mut self.wall_force[..n * nw]);
        let (radius, mass, frozen, id, xb) = (&p.radius, &p.mass, &p.frozen, &p.id, &p.x_at_build);
        let xs = SharedMut::new(&mut p.x[..n]);
        let (fs, ts) = (
            SharedMut::new(&mut p.force[..n]),
            SharedMut::new(&mut p.torque[..n]),
        );
        let (vs, ws) = (
            SharedMut::new(&mut p.v[..n]),
            SharedMut::new(&mut p.omega[..n]),
        );
        let nchunks = n.div_ceil(CHUNK);
        // the walls only on the particles that may touch one (the near list of the last
        // build, as long as the walls are those it was made for), else on all
        let near = self.near_walls_for == *walls && !self.walls_on_all;
        let near_list = &self.near_walls;
        let kick = &self.kick;
        let then = then && finish;
        if then {
            crate::shared::resize_roomy(&mut self.movers, n, 0);
        }
        let movers = SharedMut::new(&mut self.movers[..if then { n } else { 0 }]);
        // inside `run`, with the vector kicks and the walls' near list, the kicks' pass adds
        // gravity to the particles off the list (see [`Body`])
        let gravity_in_kicks = then && near && crate::simd::use_avx2();
        crate::awake::map_into(nchunks, &mut self.chunk_ends, ChunkEnd::default(), |c| {
            let r = chunk(c, n);
            let mut end = ChunkEnd::default();
            let clock = Instant::now();
            // SAFETY: chunk c owns its particles, their wall histories and wall forces
            // (and nothing reads another chunk's positions in this loop).
            let (fc, tc, x, v, w, wh, wf) = unsafe {
                (
                    fs.range(r.start, r.end),
                    ts.range(r.start, r.end),
                    xs.range(r.start, r.end),
                    vs.range(r.start, r.end),
                    ws.range(r.start, r.end),
                    wall_history.range(r.start * nw, r.end * nw),
                    wall_force.range(r.start * nw, r.end * nw),
                )
            };
            let near = {
                let view = WallView {
                    radius: &radius[r.clone()],
                    mass: &mass[r.clone()],
                    frozen: &frozen[r.clone()],
                    x,
                    v,
                    omega: w,
                    id: &id[r.clone()],
                };
                // the chunk's part of the near list (in slot order)
                let near = near.then(|| {
                    let (a, b) = (
                        near_list.partition_point(|&k| (k as usize) < r.start),
                        near_list.partition_point(|&k| (k as usize) < r.end),
                    );
                    (&near_list[a..b], r.start)
                });
                end.stats = body_forces_chunk(
                    &view,
                    walls,
                    g,
                    near,
                    gravity_in_kicks,
                    wh,
                    wf,
                    fc,
                    tc,
                    update,
                    dt,
                );
                near
            };
            let walled = Instant::now();
            end.seconds[0] = (walled - clock).as_secs_f64();
            if finish {
                let (kick, frozen, id) = (&kick[r.clone()], &frozen[r.clone()], &id[r.clone()]);
                let mut own = Integrand {
                    kick,
                    frozen,
                    f: fc,
                    t: tc,
                    xb: &xb[r.clone()],
                    id,
                    x,
                    v,
                    w,
                };
                let bad = if then {
                    // SAFETY: chunk c's own movers.
                    let m = unsafe { movers.range(r.start, r.end) };
                    // (the particles off the near list get gravity in the kicks' pass)
                    let body = near.filter(|_| gravity_in_kicks).map(|(near, first)| Body {
                        g,
                        mass: &mass[r.clone()],
                        near,
                        first,
                    });
                    let (bad, moved) = kicks_and_drift_chunk(dt, &mut own, m, body.as_ref());
                    end.moved = moved;
                    // the next step's sums start from these zeros (written while the
                    // chunk's sums are in this core's caches, not by the pair loop)
                    fc.fill(ZERO);
                    tc.fill(ZERO);
                    bad
                } else {
                    final_integrate_chunk(&mut own)
                };
                end.stats.nonfinite = min_id(end.stats.nonfinite, bad);
                end.seconds[1] = walled.elapsed().as_secs_f64();
            }
            end
        });
        for e in &self.chunk_ends[..nchunks] {
            worse_overlap(
                &mut stats,
                e.stats.max_overlap_fraction,
                e.stats.max_overlap_ids,
            );
            stats.nonfinite = min_id(stats.nonfinite, e.stats.nonfinite);
        }
        if then {
            crate::shared::resize_roomy(&mut self.chunk_moved, nchunks, ChunkMoved::default());
            for (m, e) in self.chunk_moved.iter_mut().zip(&self.chunk_ends[..nchunks]) {
                *m = e.moved;
            }
        }
        self.stats = stats;
        self.sums_zeroed = then;
        self.wall_force_fresh = true;
        // the loop's time, shared out to its parts as their summed times over the chunks
        // (all of it to the walls' part when nothing was timed)
        let now = Instant::now();
        let total = (now - t1).as_secs_f64();
        let [walls, kicks] = self.chunk_ends[..nchunks]
            .iter()
            .fold([0.0; 2], |a, e| [a[0] + e.seconds[0], a[1] + e.seconds[1]]);
        let kicks = if walls + kicks > 0.0 {
            total * kicks / (walls + kicks)
        } else {
            0.0
        };
        self.timers.walls += total - kicks;
        self.timers.integrate += kicks;
        now
    }

    /// Ids of the locals in increasing order, as slots.
    pub fn slots_by_id(&self) -> Vec<u32> {
        let n = self.particles.n_local;
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_unstable_by_key(|&s| self.particles.id[s as usize]);
        order
    }

    /// Hash of the bytes of ids, positions, velocities and angular velocities, in id order
    /// (FNV-1a, 64 bit), printed as `state checksum: <hex>`.
    pub fn checksum(&self) -> u64 {
        if self.decomp.is_some() {
            return self.global_view(false).checksum();
        }
        let p = &self.particles;
        let mut h = Fnv1a::new();
        for s in self.slots_by_id() {
            let s = s as usize;
            h.write(&p.id[s].to_le_bytes());
            for v in [p.x[s], p.v[s], p.omega[s]] {
                for c in v {
                    h.write(&c.to_le_bytes());
                }
            }
        }
        h.finish()
    }

    /// Translational and rotational kinetic energy of the mobile particles, summed in
    /// id order.
    pub fn kinetic_energy(&self) -> (f64, f64) {
        if self.decomp.is_some() {
            return self.global_view(false).kinetic_energy();
        }
        let p = &self.particles;
        let (mut kt, mut kr) = (0.0, 0.0);
        for s in self.slots_by_id() {
            let s = s as usize;
            if p.frozen[s] {
                continue;
            }
            let v = p.v[s];
            let w = p.omega[s];
            kt += p.mass[s] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            // LAMMPS compute erotate/sphere: sum I w^2 with I = 0.4 m r^2
            kr += (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) * p.radius[s] * p.radius[s] * p.mass[s];
        }
        (0.5 * kt, 0.5 * 0.4 * kr)
    }
}

/// Keeps the larger overlap (ties: the smaller ids; NaN counts as infinite).
#[inline]
pub(crate) fn worse_overlap(s: &mut StepStats, frac: f64, ids: (u64, u64)) {
    let frac = if frac.is_nan() { f64::INFINITY } else { frac };
    if frac > s.max_overlap_fraction
        || (frac == s.max_overlap_fraction && frac > 0.0 && ids < s.max_overlap_ids)
    {
        s.max_overlap_fraction = frac;
        s.max_overlap_ids = ids;
    }
}

/// The smaller of two optional ids.
#[inline]
fn min_id(a: Option<u64>, b: Option<u64>) -> Option<u64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (x, None) => x,
        (None, y) => y,
    }
}

/// `fix nve/sphere` initial integration of one chunk; returns its largest squared
/// displacement since the last build (over the list skin squared), its movers and the
/// largest squared speed of the drift.
#[inline(never)]
fn initial_integrate_chunk(dt: f64, c: &mut Integrand, movers: &mut [u32]) -> ChunkMoved {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { kicks_and_drift_avx2::<false>(dt, c, movers, None).1 };
    }
    let (kick, frozen, f, t, xb) = (c.kick, c.frozen, c.f, c.t, c.xb);
    let (x, v, w) = (&mut *c.x, &mut *c.v, &mut *c.w);
    let mut moved: f64 = 0.0;
    let mut speed2: f64 = 0.0;
    let mut count = 0;
    for k in 0..x.len() {
        if frozen[k] {
            continue;
        }
        let (dtfm, dtirotate) = (kick[k].linear, kick[k].angular);
        for a in 0..3 {
            v[k][a] += dtfm * f[k][a];
            x[k][a] += dt * v[k][a];
        }
        speed2 = speed2.max(v[k][0] * v[k][0] + v[k][1] * v[k][1] + v[k][2] * v[k][2]);
        for a in 0..3 {
            w[k][a] += dtirotate * t[k][a];
        }
        let d = [x[k][0] - xb[k][0], x[k][1] - xb[k][1], x[k][2] - xb[k][2]];
        let d2 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * kick[k].inv_skin_sq;
        moved = moved.max(d2);
        count = note_mover(movers, count, k, d2);
    }
    ChunkMoved {
        norm: moved,
        movers: count as u32,
        speed2,
    }
}

/// `|x - x_b|^2` over the squared list skin (`inv_skin_sq` its inverse), the squares
/// summed in scalar order, for the position `x` in lanes 0..3.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn moved_norm_avx2(x: std::arch::x86_64::__m256d, xb: &Vec3, inv_skin_sq: f64) -> f64 {
    use std::arch::x86_64::*;
    let d = _mm256_sub_pd(x, crate::simd::load3(xb.as_ptr()));
    norm2_avx2(d) * inv_skin_sq
}

/// `|v|^2` of the vector `v` in lanes 0..3, the squares summed in scalar order.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn norm2_avx2(v: std::arch::x86_64::__m256d) -> f64 {
    use std::arch::x86_64::*;
    let vv = _mm256_mul_pd(v, v);
    let lo = _mm256_castpd256_pd128(vv);
    let s = _mm_add_sd(
        _mm_add_sd(lo, _mm_unpackhi_pd(lo, lo)),
        _mm256_extractf128_pd::<1>(vv),
    );
    _mm_cvtsd_f64(s)
}

/// Lists particle `k` as the chunk's next mover when its `d2` (displacement over skin,
/// squared) makes it one; returns the new count. Every index is written and kept by the
/// count, so that the test has no branch; a NaN displacement is a mover.
#[inline(always)]
fn note_mover(movers: &mut [u32], count: usize, k: usize, d2: f64) -> usize {
    movers[count] = k as u32;
    count + (d2 >= MOVER_NORM || d2.is_nan()) as usize
}

/// The step's final integration of one chunk ([`final_integrate_chunk`]) and the next
/// step's initial integration ([`initial_integrate_chunk`]) in one pass over its
/// particles: the same operations on each particle in the same order (the second
/// half-kick, the finiteness test, the next first half-kick and drift, the movers' test),
/// so the same bits and results as the two calls.
///
/// With `body` (only where the vector kernels are used), the forces still lack gravity
/// off `body`'s near list, which the pass adds first ([`Body`]).
fn kicks_and_drift_chunk(
    dt: f64,
    c: &mut Integrand,
    movers: &mut [u32],
    body: Option<&Body>,
) -> (Option<u64>, ChunkMoved) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { kicks_and_drift_avx2::<true>(dt, c, movers, body) };
    }
    assert!(
        body.is_none(),
        "gravity in the kicks' pass needs the vector kicks"
    );
    let bad = final_integrate_chunk(c);
    (bad, initial_integrate_chunk(dt, c, movers))
}

/// [`kicks_and_drift_chunk`] (`FINAL`) or [`initial_integrate_chunk`] alone with each
/// `Vec3` update in the lanes of one AVX2 vector (lane-wise the same operations; the
/// finiteness test on the lanes, [`state_finite_avx2`], and `|d|^2` in scalar order, as
/// the scalar code), and four particles at once in three vectors per array where four in
/// a row are mobile and off the near list ([`kicks_and_drift_block4`], the same bits).
/// Without `FINAL`, `id` is not read and no particle is reported; with `FINAL` and
/// `body`, the forces get gravity off `body`'s near list first ([`Body`]).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn kicks_and_drift_avx2<const FINAL: bool>(
    dt: f64,
    c: &mut Integrand,
    movers: &mut [u32],
    body: Option<&Body>,
) -> (Option<u64>, ChunkMoved) {
    use crate::simd::{load3, store3};
    use std::arch::x86_64::*;
    let n = c.x.len();
    let g = body.map_or([0.0; 3], |b| b.g);
    let gv = _mm256_setr_pd(g[0], g[1], g[2], 0.0);
    let mut next_near = 0;
    let x = &mut *c.x;
    let (kick, frozen, f, t, xb, v, w, movers) = (
        &c.kick[..n],
        &c.frozen[..n],
        &c.f[..n],
        &c.t[..n],
        &c.xb[..n],
        &mut c.v[..n],
        &mut c.w[..n],
        &mut movers[..n],
    );
    let id = if FINAL { &c.id[..n] } else { c.id };
    let dtv = _mm256_set1_pd(dt);
    let mut bad: Option<u64> = None;
    let mut moved: f64 = 0.0;
    let mut speed2: f64 = 0.0;
    let mut count = 0;
    let mut moved_v = _mm256_setzero_pd();
    let mut speed_v = _mm256_setzero_pd();
    let mut k = 0;
    while k < n {
        // four particles at once where none is frozen nor (with a body) on the near list
        if k + 4 <= n && (frozen.as_ptr().add(k) as *const u32).read_unaligned() == 0 {
            let near_free = match (FINAL, body) {
                (true, Some(b)) => {
                    near_from(b.near, &mut next_near, b.first + k) >= b.first + k + 4
                }
                _ => true,
            };
            if near_free {
                let block = Block4 {
                    kick: kick.as_ptr().add(k) as *const f64,
                    f: f.as_ptr().add(k) as *const f64,
                    t: t.as_ptr().add(k) as *const f64,
                    xb: xb.as_ptr().add(k) as *const f64,
                    x: x.as_mut_ptr().add(k) as *mut f64,
                    v: v.as_mut_ptr().add(k) as *mut f64,
                    w: w.as_mut_ptr().add(k) as *mut f64,
                };
                let gravity = match (FINAL, body) {
                    (true, Some(b)) => Some((b.mass.as_ptr().add(k), b.g)),
                    _ => None,
                };
                let (d2, s2, bad4) = kicks_and_drift_block4::<FINAL>(dt, &block, gravity);
                if bad4 != 0 {
                    for l in 0..4 {
                        if bad4 >> l & 1 != 0 {
                            bad = min_id(bad, Some(id[k + l]));
                        }
                    }
                }
                // (`max_pd` keeps its second operand where the first is NaN, as `f64::max`
                // keeps the number)
                moved_v = _mm256_max_pd(d2, moved_v);
                speed_v = _mm256_max_pd(s2, speed_v);
                // (`note_mover`'s test in the lanes: `d2 >= MOVER_NORM` or NaN; calling it
                // lane by lane made the pass 5-8% slower)
                let bits = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NLT_UQ>(
                    d2,
                    _mm256_set1_pd(MOVER_NORM),
                ));
                for l in 0..4 {
                    *movers.get_unchecked_mut(count) = (k + l) as u32;
                    count += (bits >> l & 1) as usize;
                }
                k += 4;
                continue;
            }
        }
        if frozen[k] {
            k += 1;
            continue;
        }
        let (dtfm, dtirotate) = (
            _mm256_set1_pd(kick[k].linear),
            _mm256_set1_pd(kick[k].angular),
        );
        let (mut fv, tv) = (load3(f[k].as_ptr()), load3(t[k].as_ptr()));
        if let (true, Some(b)) = (FINAL, body) {
            // gravity (`f + m g`, lane by lane, as `body_forces_chunk`), unless the
            // particle is on the near list (which got it, and the walls after it, before)
            if near_from(b.near, &mut next_near, b.first + k) != b.first + k {
                fv = _mm256_add_pd(fv, _mm256_mul_pd(_mm256_set1_pd(b.mass[k]), gv));
            }
        }
        let (fk, tk) = (_mm256_mul_pd(dtfm, fv), _mm256_mul_pd(dtirotate, tv));
        let x0 = load3(x[k].as_ptr());
        let (mut v1, mut w1) = (load3(v[k].as_ptr()), load3(w[k].as_ptr()));
        if FINAL {
            // the final integration and its test
            v1 = _mm256_add_pd(v1, fk);
            w1 = _mm256_add_pd(w1, tk);
            if !state_finite_avx2(x0, v1, w1) {
                bad = min_id(bad, Some(id[k]));
            }
        }
        // the next step's first half-kick and drift
        let v2 = _mm256_add_pd(v1, fk);
        let x2 = _mm256_add_pd(x0, _mm256_mul_pd(dtv, v2));
        let w2 = _mm256_add_pd(w1, tk);
        store3(v[k].as_mut_ptr(), v2);
        store3(x[k].as_mut_ptr(), x2);
        store3(w[k].as_mut_ptr(), w2);
        let d2 = moved_norm_avx2(x2, &xb[k], kick[k].inv_skin_sq);
        moved = moved.max(d2);
        speed2 = speed2.max(norm2_avx2(v2));
        count = note_mover(movers, count, k, d2);
        k += 1;
    }
    let mut lanes = [0.0f64; 4];
    _mm256_storeu_pd(lanes.as_mut_ptr(), moved_v);
    for l in lanes {
        moved = moved.max(l);
    }
    _mm256_storeu_pd(lanes.as_mut_ptr(), speed_v);
    for l in lanes {
        speed2 = speed2.max(l);
    }
    (
        bad,
        ChunkMoved {
            norm: moved,
            movers: count as u32,
            speed2,
        },
    )
}

/// The first slot of the (increasing) near list `near` at or after `slot`, `usize::MAX`
/// past its end; `at` is advanced over the entries below `slot` (calls with increasing
/// slots walk the list once).
#[inline(always)]
fn near_from(near: &[u32], at: &mut usize, slot: usize) -> usize {
    while *at < near.len() && (near[*at] as usize) < slot {
        *at += 1;
    }
    near.get(*at).map_or(usize::MAX, |&s| s as usize)
}

/// Four records of three doubles, in three vectors (lane `j` of vector `r` is field
/// `(4r + j) % 3` of record `(4r + j) / 3`), as one vector per field: `[a0 a1 a2 a3]`,
/// `[b0 b1 b2 b3]`, `[c0 c1 c2 c3]`.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn fields3(v: [std::arch::x86_64::__m256d; 3]) -> [std::arch::x86_64::__m256d; 3] {
    use std::arch::x86_64::*;
    // v = [a0 b0 c0 a1] [b1 c1 a2 b2] [c2 a3 b3 c3]
    let a = _mm256_blend_pd::<0b1000>(
        _mm256_blend_pd::<0b0100>(_mm256_permute4x64_pd::<0b00_00_11_00>(v[0]), v[1]),
        _mm256_permute4x64_pd::<0b01_00_00_00>(v[2]),
    );
    let b = _mm256_blend_pd::<0b1000>(
        _mm256_blend_pd::<0b0110>(
            _mm256_permute4x64_pd::<0b00_00_00_01>(v[0]),
            _mm256_permute4x64_pd::<0b00_11_00_00>(v[1]),
        ),
        _mm256_permute4x64_pd::<0b10_00_00_00>(v[2]),
    );
    let c = _mm256_blend_pd::<0b1100>(
        _mm256_blend_pd::<0b0010>(_mm256_permute4x64_pd::<0b00_00_00_10>(v[0]), v[1]),
        _mm256_permute4x64_pd::<0b11_00_00_00>(v[2]),
    );
    [a, b, c]
}

/// Four consecutive particles' kick factors and states for [`kicks_and_drift_block4`]:
/// pointers to their twelve doubles in each array (`kick`: the four [`Kick`]s).
#[cfg(target_arch = "x86_64")]
struct Block4 {
    kick: *const f64,
    f: *const f64,
    t: *const f64,
    xb: *const f64,
    x: *mut f64,
    v: *mut f64,
    w: *mut f64,
}

/// [`kicks_and_drift_avx2`]'s updates of four consecutive mobile particles off the near
/// list, their twelve doubles of each array in three vectors (lane `j` of vector `r` is
/// component `(4r + j) % 3` of particle `(4r + j) / 3`) and each particle's factors spread
/// over its own lanes: lane by lane the operations of the one-particle path, so the same
/// bits. `gravity`: the four masses and `g`, added to the forces first. Returns the four
/// `|x - x_b|^2 / s^2` and the four squared speeds of the drift (the squares summed in
/// scalar order) and, with `FINAL`, the particles (bits 0..4) whose state is not finite.
///
/// # Safety
/// The CPU must have AVX2; the pointers must reach twelve doubles each.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn kicks_and_drift_block4<const FINAL: bool>(
    dt: f64,
    b: &Block4,
    gravity: Option<(*const f64, Vec3)>,
) -> (std::arch::x86_64::__m256d, std::arch::x86_64::__m256d, u32) {
    use std::arch::x86_64::*;
    let ld = |p: *const f64| {
        [
            _mm256_loadu_pd(p),
            _mm256_loadu_pd(p.add(4)),
            _mm256_loadu_pd(p.add(8)),
        ]
    };
    let st = |p: *mut f64, v: [__m256d; 3]| {
        for (r, v) in v.into_iter().enumerate() {
            _mm256_storeu_pd(p.add(4 * r), v);
        }
    };
    // one factor per particle, [q0 q1 q2 q3], spread over the particles' lanes
    let spread = |q: __m256d| {
        [
            _mm256_permute4x64_pd::<0b01_00_00_00>(q),
            _mm256_permute4x64_pd::<0b10_10_01_01>(q),
            _mm256_permute4x64_pd::<0b11_11_11_10>(q),
        ]
    };
    // the Kicks [l a s] of the four, in three vectors: each field's four values
    let [linear, angular, inv_skin_sq] = fields3(ld(b.kick));
    let (dtfm, dtirotate) = (spread(linear), spread(angular));
    let mut f = ld(b.f);
    if let Some((mass, g)) = gravity {
        let m = spread(_mm256_loadu_pd(mass));
        let gl = [
            _mm256_setr_pd(g[0], g[1], g[2], g[0]),
            _mm256_setr_pd(g[1], g[2], g[0], g[1]),
            _mm256_setr_pd(g[2], g[0], g[1], g[2]),
        ];
        for r in 0..3 {
            f[r] = _mm256_add_pd(f[r], _mm256_mul_pd(m[r], gl[r]));
        }
    }
    let t = ld(b.t);
    let (x0, mut v1, mut w1) = (ld(b.x), ld(b.v), ld(b.w));
    let fk: [__m256d; 3] = std::array::from_fn(|r| _mm256_mul_pd(dtfm[r], f[r]));
    let tk: [__m256d; 3] = std::array::from_fn(|r| _mm256_mul_pd(dtirotate[r], t[r]));
    let mut bad = 0;
    if FINAL {
        for r in 0..3 {
            v1[r] = _mm256_add_pd(v1[r], fk[r]);
            w1[r] = _mm256_add_pd(w1[r], tk[r]);
        }
        // (`x - x` is +0 where finite, NaN where not: as `state_finite_avx2`)
        let m: [u32; 3] = std::array::from_fn(|r| {
            let z = _mm256_add_pd(
                _mm256_add_pd(_mm256_sub_pd(x0[r], x0[r]), _mm256_sub_pd(v1[r], v1[r])),
                _mm256_sub_pd(w1[r], w1[r]),
            );
            _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_UNORD_Q>(z, z)) as u32
        });
        if m[0] | m[1] | m[2] != 0 {
            let lanes = m[0] | m[1] << 4 | m[2] << 8;
            for p in 0..4 {
                bad |= ((lanes >> (3 * p) & 0b111 != 0) as u32) << p;
            }
        }
    }
    let dtv = _mm256_set1_pd(dt);
    let v2: [__m256d; 3] = std::array::from_fn(|r| _mm256_add_pd(v1[r], fk[r]));
    let x2: [__m256d; 3] = std::array::from_fn(|r| _mm256_add_pd(x0[r], _mm256_mul_pd(dtv, v2[r])));
    let w2: [__m256d; 3] = std::array::from_fn(|r| _mm256_add_pd(w1[r], tk[r]));
    st(b.v, v2);
    st(b.x, x2);
    st(b.w, w2);
    // the squared displacements' components, one vector each for the four particles
    let xb = ld(b.xb);
    let dd: [__m256d; 3] = std::array::from_fn(|r| {
        let d = _mm256_sub_pd(x2[r], xb[r]);
        _mm256_mul_pd(d, d)
    });
    let [sx, sy, sz] = fields3(dd);
    let d2 = _mm256_mul_pd(_mm256_add_pd(_mm256_add_pd(sx, sy), sz), inv_skin_sq);
    let [vx, vy, vz] = fields3(std::array::from_fn(|r| _mm256_mul_pd(v2[r], v2[r])));
    let s2 = _mm256_add_pd(_mm256_add_pd(vx, vy), vz);
    (d2, s2, bad)
}

/// `fix nve/sphere` final integration of one chunk; returns the smallest id of a particle
/// with a non-finite state.
#[inline(never)]
fn final_integrate_chunk(c: &mut Integrand) -> Option<u64> {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { final_integrate_avx2(c) };
    }
    let (kick, frozen, f, t, x, id) = (c.kick, c.frozen, c.f, c.t, &*c.x, c.id);
    let (v, w) = (&mut *c.v, &mut *c.w);
    let mut bad: Option<u64> = None;
    for k in 0..v.len() {
        if frozen[k] {
            continue;
        }
        let (dtfm, dtirotate) = (kick[k].linear, kick[k].angular);
        for a in 0..3 {
            v[k][a] += dtfm * f[k][a];
        }
        for a in 0..3 {
            w[k][a] += dtirotate * t[k][a];
        }
        if !state_finite(&x[k], &v[k], &w[k]) {
            bad = min_id(bad, Some(id[k]));
        }
    }
    bad
}

/// Whether every component of a position, velocity and angular velocity is finite.
#[inline(always)]
fn state_finite(x: &Vec3, v: &Vec3, w: &Vec3) -> bool {
    x.iter().chain(v).chain(w).all(|c| c.is_finite())
}

/// [`state_finite`] for the three vectors' lanes 0..3 (`x - x` is +0 for a finite `x`
/// and NaN for an infinity or a NaN, and a sum of them NaN where any is).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn state_finite_avx2(
    x: std::arch::x86_64::__m256d,
    v: std::arch::x86_64::__m256d,
    w: std::arch::x86_64::__m256d,
) -> bool {
    use std::arch::x86_64::*;
    let t = _mm256_add_pd(
        _mm256_add_pd(_mm256_sub_pd(x, x), _mm256_sub_pd(v, v)),
        _mm256_sub_pd(w, w),
    );
    _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_UNORD_Q>(t, t)) & 0b111 == 0
}

/// [`final_integrate_chunk`] with each `Vec3` update in the lanes of one AVX2 vector
/// (lane-wise the same operations; the finiteness test on the lanes,
/// [`state_finite_avx2`]).
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn final_integrate_avx2(c: &mut Integrand) -> Option<u64> {
    use crate::simd::{load3, store3};
    use std::arch::x86_64::*;
    let n = c.v.len();
    let v = &mut *c.v;
    let (kick, frozen, f, t, x, id, w) = (
        &c.kick[..n],
        &c.frozen[..n],
        &c.f[..n],
        &c.t[..n],
        &c.x[..n],
        &c.id[..n],
        &mut c.w[..n],
    );
    let mut bad: Option<u64> = None;
    for k in 0..n {
        if frozen[k] {
            continue;
        }
        let (dtfm, dtirotate) = (
            _mm256_set1_pd(kick[k].linear),
            _mm256_set1_pd(kick[k].angular),
        );
        let v1 = _mm256_add_pd(
            load3(v[k].as_ptr()),
            _mm256_mul_pd(dtfm, load3(f[k].as_ptr())),
        );
        let w1 = _mm256_add_pd(
            load3(w[k].as_ptr()),
            _mm256_mul_pd(dtirotate, load3(t[k].as_ptr())),
        );
        store3(v[k].as_mut_ptr(), v1);
        store3(w[k].as_mut_ptr(), w1);
        if !state_finite_avx2(load3(x[k].as_ptr()), v1, w1) {
            bad = min_id(bad, Some(id[k]));
        }
    }
    bad
}

/// Which chunks of locals each chunk of owner rows writes lower entries into, so that a
/// chunk's sum over its lower partners ([`gather_chunk`]) is made in the pair loop as soon
/// as the last of them is done, while the entries are still in the caches (made in a loop
/// after the pair loop, they came back from memory: an experiment there reading each
/// chunk's entries twice took 1.12 s the first time and 0.49 s the second in the
/// benchmark's 2000 steps on 1 thread, docs/performance.md). The sum is the same
/// per particle whoever makes it and whenever its inputs are complete, so the bits are
/// those of a loop after the pair loop.
#[derive(Default, Debug)]
struct GatherDeps {
    /// What the dependencies were made for: the list's generation and the chunk bounds
    /// (owner rows of locals, then of other processes' ghosts; the locals' count among
    /// them).
    made_for: (u64, Vec<usize>),
    /// Per chunk of owner rows: the chunks of locals it writes (its own, for a chunk of
    /// locals, among them), increasing.
    writes: Vec<Vec<u32>>,
    /// Per chunk of locals: how many chunks write it.
    writers: Vec<u32>,
    /// Per chunk of locals: the writers not done yet in this step's pair loop.
    pending: Vec<std::sync::atomic::AtomicU32>,
    /// The sums the last chunk taken completes, in parts (`b * GATHER_PARTS + k`: part
    /// `k` of chunk `b`), taken by whichever worker is free ([`GatherDeps::take_tail`]):
    /// the first `tail_len` entries, handed out from `tail_next`.
    tail: Vec<std::sync::atomic::AtomicU32>,
    tail_len: std::sync::atomic::AtomicUsize,
    tail_next: std::sync::atomic::AtomicUsize,
    /// The last chunk taken in this step's pair loop, shared in parts.
    split: SplitChunk,
}

/// Parts of the pair loop's last chunk taken: its owner rows in [`KERNEL_PARTS`] ranges,
/// taken by whichever worker is free, and their statistics merged.
#[derive(Debug)]
struct SplitChunk {
    /// The chunk offered in parts, plus one (0: none yet).
    chunk: std::sync::atomic::AtomicUsize,
    /// The next part to take.
    next: std::sync::atomic::AtomicUsize,
    /// Parts done.
    done: std::sync::atomic::AtomicUsize,
    /// The parts' statistics, merged.
    stats: std::sync::Mutex<StepStats>,
}

impl Default for SplitChunk {
    fn default() -> Self {
        SplitChunk {
            chunk: Default::default(),
            next: Default::default(),
            done: Default::default(),
            stats: std::sync::Mutex::new(StepStats::none()),
        }
    }
}

/// Parts the pair loop's last chunk taken is shared in.
const KERNEL_PARTS: usize = 4;

impl SplitChunk {
    /// Before a pair loop.
    fn arm(&self) {
        use std::sync::atomic::Ordering::Relaxed;
        for a in [&self.chunk, &self.next, &self.done] {
            a.store(0, Relaxed);
        }
        *self.stats.lock().unwrap_or_else(|e| e.into_inner()) = StepStats::none();
    }

    /// Offers chunk `c`'s parts (its taker only, once a loop).
    fn offer(&self, c: usize) {
        self.chunk
            .store(c + 1, std::sync::atomic::Ordering::Release);
    }

    /// The next part offered, if any is left: `(chunk, part)`.
    fn take(&self) -> Option<(usize, usize)> {
        use std::sync::atomic::Ordering::{AcqRel, Acquire};
        let c = self.chunk.load(Acquire);
        if c == 0 || self.next.load(Acquire) >= KERNEL_PARTS {
            return None;
        }
        let k = self.next.fetch_add(1, AcqRel);
        (k < KERNEL_PARTS).then_some((c - 1, k))
    }

    /// Adds a part's statistics.
    fn merge(&self, st: &StepStats) {
        let mut m = self.stats.lock().unwrap_or_else(|e| e.into_inner());
        m.contacts += st.contacts;
        worse_overlap(&mut m, st.max_overlap_fraction, st.max_overlap_ids);
        m.nonfinite = min_id(m.nonfinite, st.nonfinite);
    }

    /// Counts a part done: whether it was the chunk's last (acquire-release: its caller
    /// sees every part's writes).
    fn part_done(&self) -> bool {
        self.done.fetch_add(1, std::sync::atomic::Ordering::AcqRel) + 1 == KERNEL_PARTS
    }

    /// After the loop: the chunk shared in parts, if any, and its statistics.
    fn result(&self) -> Option<(usize, StepStats)> {
        use std::sync::atomic::Ordering::Acquire;
        let c = self.chunk.load(Acquire);
        (c > 0).then(|| {
            debug_assert_eq!(self.done.load(Acquire), KERNEL_PARTS);
            (c - 1, *self.stats.lock().unwrap_or_else(|e| e.into_inner()))
        })
    }
}

/// Parts of a chunk's sum over lower partners that the last part of the pair loop's last
/// chunk hands out (slots of [`CHUNK`] / `GATHER_PARTS` each).
const GATHER_PARTS: usize = 4;

impl GatherDeps {
    /// Makes the dependencies again when the lists or chunks changed since they were made.
    fn refresh(
        &mut self,
        nl: &NeighborList,
        p: &crate::particles::Particles,
        bounds: &[usize],
        n_local_chunks: usize,
    ) {
        if self.made_for.0 == nl.generation && self.made_for.1 == bounds {
            return;
        }
        let nchunks = bounds.len().saturating_sub(1);
        if self.writes.len() < nchunks {
            // (room for more chunks than a row's reach spans, so that later builds
            // do not allocate in the step loop)
            self.writes.resize_with(nchunks, || Vec::with_capacity(32));
        }
        let (pair_start, partner, source) = (&nl.pair_start, &nl.partner, &p.source);
        crate::awake::for_each_mut(&mut self.writes[..nchunks], |c, out| {
            out.clear();
            if c < n_local_chunks {
                out.push(c as u32);
            }
            for q in pair_start[bounds[c]] as usize..pair_start[bounds[c + 1]] as usize {
                // (as `partner_pos_chunk`: a partner on another process has no entries here)
                let j = source[partner[q] as usize];
                if j == crate::particles::NONE {
                    continue;
                }
                let b = j / CHUNK as u32;
                if !out.contains(&b) {
                    out.push(b);
                }
            }
            out.sort_unstable();
        });
        self.writers.clear();
        self.writers.resize(n_local_chunks, 0);
        for w in &self.writes[..nchunks] {
            for &b in w {
                self.writers[b as usize] += 1;
            }
        }
        if self.pending.len() < n_local_chunks {
            self.pending
                .resize_with(n_local_chunks, || std::sync::atomic::AtomicU32::new(0));
        }
        if self.tail.len() < n_local_chunks * GATHER_PARTS {
            self.tail.resize_with(n_local_chunks * GATHER_PARTS, || {
                std::sync::atomic::AtomicU32::new(0)
            });
        }
        self.made_for.0 = nl.generation;
        self.made_for.1.clear();
        self.made_for.1.extend_from_slice(bounds);
    }

    /// Sets every chunk's pending writers, before a pair loop.
    fn arm(&self) {
        use std::sync::atomic::Ordering::Relaxed;
        for (p, &w) in self.pending.iter().zip(&self.writers) {
            p.store(w, Relaxed);
        }
        self.tail_len.store(0, Relaxed);
        self.tail_next.store(0, Relaxed);
        self.split.arm();
    }

    /// Hands out the parts of chunks `sums` (the last part of the split chunk only, once a
    /// loop).
    fn hand_out(&self, sums: impl Iterator<Item = usize>) {
        use std::sync::atomic::Ordering::{Relaxed, Release};
        let mut k = 0;
        for b in sums {
            for part in 0..GATHER_PARTS {
                self.tail[k].store((b * GATHER_PARTS + part) as u32, Relaxed);
                k += 1;
            }
        }
        // (release: a taker that sees the length sees the parts, and through the pending
        // counts every writer's entries)
        self.tail_len.store(k, Release);
    }

    /// The next part handed out, if any is left now: `(chunk, part)`.
    fn take_tail(&self) -> Option<(usize, usize)> {
        use std::sync::atomic::Ordering::{AcqRel, Acquire, Relaxed};
        let len = self.tail_len.load(Acquire);
        let mut i = self.tail_next.load(Relaxed);
        while i < len {
            match self
                .tail_next
                .compare_exchange_weak(i, i + 1, AcqRel, Relaxed)
            {
                Ok(_) => {
                    let t = self.tail[i].load(Relaxed) as usize;
                    return Some((t / GATHER_PARTS, t % GATHER_PARTS));
                }
                Err(now) => i = now,
            }
        }
        None
    }

    /// Counts chunk `c`'s kernels done; the chunks whose last writer that was (each goes to
    /// one caller only).
    fn completed_by(&self, c: usize) -> impl Iterator<Item = usize> + '_ {
        self.writes[c].iter().filter_map(move |&b| {
            // (acquire-release: whoever sees the count reach zero sees every writer's
            // entries and the chunk's own sums)
            let left = self.pending[b as usize].fetch_sub(1, std::sync::atomic::Ordering::AcqRel);
            (left == 1).then_some(b as usize)
        })
    }
}

/// Adds to each particle of a chunk what its lower-id partners wrote for it (`-F`,
/// `-R t`), in increasing id.
#[inline(never)]
fn gather_chunk(
    first: usize,
    full_start: &[u32],
    pair_start: &[u32],
    lower: &[PairForce],
    radius: &[f64],
    fc: &mut [Vec3],
    tc: &mut [Vec3],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { gather_chunk_avx2(first, full_start, pair_start, lower, radius, fc, tc) };
    }
    let base = (full_start[first] - pair_start[first]) as usize;
    for k in 0..fc.len() {
        let i = first + k;
        let (mut f, mut tq) = (fc[k], tc[k]);
        let ri = radius[i];
        let (s, e) = (
            (full_start[i] - pair_start[i]) as usize - base,
            (full_start[i + 1] - pair_start[i + 1]) as usize - base,
        );
        for l in &lower[s..e] {
            f = [f[0] - l.force[0], f[1] - l.force[1], f[2] - l.force[2]];
            tq = [
                tq[0] - ri * l.torque[0],
                tq[1] - ri * l.torque[1],
                tq[2] - ri * l.torque[2],
            ];
        }
        fc[k] = f;
        tc[k] = tq;
    }
}

/// Entries per particle [`gather_chunk_avx2`] takes without a branch.
const GATHER_SLOTS: usize = 8;

/// The zero force entry [`gather_chunk_avx2`] subtracts in the slots past a particle's
/// last entry.
static ZERO_ENTRY: PairForce = PairForce {
    force: ZERO,
    torque: ZERO,
};

/// [`gather_chunk`] in AVX2 lanes: a force entry is loaded as `(F, t_x)` and `(t_y, t_z)`
/// and subtracted times `(1, 1, 1, R)` and `(R, R)` (multiplying by 1 is exact), so every
/// component gets the same operations in the same order.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gather_chunk_avx2(
    first: usize,
    full_start: &[u32],
    pair_start: &[u32],
    lower: &[PairForce],
    radius: &[f64],
    fc: &mut [Vec3],
    tc: &mut [Vec3],
) {
    use std::arch::x86_64::*;
    let n = fc.len();
    let (full_start, pair_start) = (
        &full_start[first..first + n + 1],
        &pair_start[first..first + n + 1],
    );
    let (radius, tc) = (&radius[first..first + n], &mut tc[..n]);
    let base = (full_start[0] - pair_start[0]) as usize;
    for k in 0..n {
        let ri = radius[k];
        let (s, e) = (
            (full_start[k] - pair_start[k]) as usize - base,
            (full_start[k + 1] - pair_start[k + 1]) as usize - base,
        );
        let (f, tq) = (fc[k], tc[k]);
        // (f, tq_x) and (tq_y, tq_z)
        let mut a = _mm256_setr_pd(f[0], f[1], f[2], tq[0]);
        let mut b = _mm_setr_pd(tq[1], tq[2]);
        let (ra, rb) = (_mm256_setr_pd(1.0, 1.0, 1.0, ri), _mm_set1_pd(ri));
        // the first GATHER_SLOTS entries without a branch (past the last, the zero entry:
        // subtracting +0 and R * +0 changes no value, a zero's sign included), so that
        // the loop's exit does not mispredict at every particle; then the rest
        let entries = lower.as_ptr();
        let mut sub = |p: *const PairForce| {
            let p = p as *const f64;
            a = _mm256_sub_pd(a, _mm256_mul_pd(_mm256_loadu_pd(p), ra));
            b = _mm_sub_pd(b, _mm_mul_pd(_mm_loadu_pd(p.add(4)), rb));
        };
        for u in 0..GATHER_SLOTS {
            let l = s + u;
            sub(if l < e {
                entries.add(l)
            } else {
                &ZERO_ENTRY as *const PairForce
            });
        }
        for l in s + GATHER_SLOTS..e {
            sub(entries.add(l));
        }
        let mut o = [0.0f64; 6];
        _mm256_storeu_pd(o.as_mut_ptr(), a);
        _mm_storeu_pd(o.as_mut_ptr().add(4), b);
        fc[k] = [o[0], o[1], o[2]];
        tc[k] = [o[3], o[4], o[5]];
    }
}

/// What one chunk's end of the force computation found: the walls' worst overlap and the
/// lowest id with a non-finite force or, after the second half-kick, state, and the
/// seconds of its parts (body forces and walls, kicks).
#[derive(Clone, Copy, Debug)]
struct ChunkEnd {
    stats: StepStats,
    seconds: [f64; 2],
    /// The next step's initial integration, when made here: as `chunk_moved`.
    moved: ChunkMoved,
}

impl Default for ChunkEnd {
    fn default() -> Self {
        ChunkEnd {
            stats: StepStats::none(),
            seconds: [0.0; 2],
            moved: ChunkMoved::default(),
        }
    }
}

/// One chunk's particles as the integrations read and move them (every slice the
/// chunk's, from its first slot): half-step factors, frozen flags, forces, torques,
/// positions at the last build (for the movers' test) and ids (read only with the final
/// kick, for the finiteness test), and the positions, velocities and angular velocities
/// they move.
struct Integrand<'a> {
    kick: &'a [Kick],
    frozen: &'a [bool],
    f: &'a [Vec3],
    t: &'a [Vec3],
    xb: &'a [Vec3],
    id: &'a [u64],
    x: &'a mut [Vec3],
    v: &'a mut [Vec3],
    w: &'a mut [Vec3],
}

/// What the fused end of a step ([`kicks_and_drift_avx2`] with a body) adds to a chunk's
/// mobile particles' forces before their kicks: gravity `g` (masses `mass`), except on
/// the particles of the near list `near` (slots, from the chunk's first slot `first`
/// on), to which [`body_forces_chunk`] gave gravity and the walls before. (Frozen
/// particles are left out: their sums are zeroed after the pass.)
struct Body<'a> {
    g: Vec3,
    mass: &'a [f64],
    near: &'a [u32],
    first: usize,
}

/// The particles of one chunk, as the walls read them (indexed from the chunk's first).
struct WallView<'a> {
    radius: &'a [f64],
    mass: &'a [f64],
    frozen: &'a [bool],
    x: &'a [Vec3],
    v: &'a [Vec3],
    omega: &'a [Vec3],
    id: &'a [u64],
}

/// Gravity, walls (in order) and freezing for one chunk of particles: the walls on every
/// particle with `near` `None`, else, after gravity, only on the mobile ones of the list
/// `near` (`(slots, first)`: slots of the chunk that starts at slot `first`). Returns the
/// largest wall overlap and the smallest id with a non-finite force (`contacts` zero).
/// With `near_only` (and a near list), only the near list's mobile particles, each getting
/// gravity and then the walls: the others get gravity in the kicks' pass (see [`Body`]),
/// which also zeroes the frozen ones' sums, and whose test of the state catches a mobile
/// particle's non-finite force (so it is not tested here).
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn body_forces_chunk(
    p: &WallView,
    walls: &[crate::wall::Wall],
    g: Vec3,
    near: Option<(&[u32], usize)>,
    near_only: bool,
    wh: &mut [Vec3],
    wf: &mut [Vec3],
    fc: &mut [Vec3],
    tc: &mut [Vec3],
    update: bool,
    dt: f64,
) -> StepStats {
    let nw = walls.len();
    let mut worst = StepStats::none();
    // the chunk's slices, so that the loop indexes them without bounds checks
    let n = fc.len();
    let (frozen, mass, radius) = (&p.frozen[..n], &p.mass[..n], &p.radius[..n]);
    let (x, v, omega, id) = (&p.x[..n], &p.v[..n], &p.omega[..n], &p.id[..n]);
    let (tc, wh, wf) = (&mut tc[..n], &mut wh[..n * nw], &mut wf[..n * nw]);
    let with_walls = near.is_none();
    let near_only = near_only && !with_walls;
    let mut bad = None;
    for k in 0..if near_only { 0 } else { n } {
        if frozen[k] {
            fc[k] = ZERO;
            tc[k] = ZERO;
            continue;
        }
        let (m, ri) = (mass[k], radius[k]);
        let (f, tq) = (&mut fc[k], &mut tc[k]);
        *f = [f[0] + m * g[0], f[1] + m * g[1], f[2] + m * g[2]];
        if with_walls {
            let (h, fw) = (&mut wh[k * nw..(k + 1) * nw], &mut wf[k * nw..(k + 1) * nw]);
            let q = (x[k], v[k], omega[k], ri, m, id[k]);
            walls_on(walls, q, h, fw, f, tq, update, dt, &mut worst);
        }
        if !finite(f, tq) {
            bad = min_id(bad, Some(id[k]));
        }
    }
    if let Some((list, first)) = near {
        for &k in list {
            let k = k as usize - first;
            if frozen[k] {
                continue;
            }
            let (h, fw) = (&mut wh[k * nw..(k + 1) * nw], &mut wf[k * nw..(k + 1) * nw]);
            let (f, tq) = (&mut fc[k], &mut tc[k]);
            let m = mass[k];
            if near_only {
                *f = [f[0] + m * g[0], f[1] + m * g[1], f[2] + m * g[2]];
            }
            let q = (x[k], v[k], omega[k], radius[k], m, id[k]);
            walls_on(walls, q, h, fw, f, tq, update, dt, &mut worst);
            if !near_only && !finite(f, tq) {
                bad = min_id(bad, Some(id[k]));
            }
        }
    }
    worst.nonfinite = bad;
    worst
}

thread_local! {
    /// Each thread's store of the touching pairs of the chunk it works on.
    static TOUCHING: std::cell::RefCell<TouchingStore> =
        std::cell::RefCell::new(TouchingStore::default());
}

/// The walls, in order, on one particle `(x, v, omega, radius, mass, id)` with its wall
/// histories `h` and wall forces `fw`, adding to `f`, `tq`; the worst overlap into `worst`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn walls_on(
    walls: &[crate::wall::Wall],
    q: (Vec3, Vec3, Vec3, f64, f64, u64),
    h: &mut [Vec3],
    fw: &mut [Vec3],
    f: &mut Vec3,
    tq: &mut Vec3,
    update: bool,
    dt: f64,
    worst: &mut StepStats,
) {
    let (x, v, omega, ri, m, id) = q;
    for (w, (wall, h)) in walls.iter().zip(h.iter_mut()).enumerate() {
        if let Some((ov, force)) = wall.apply(x, v, omega, ri, m, h, f, tq, update, dt) {
            // (every touch: `contacts()` reports it, a zero overlap too)
            fw[w] = force;
            if ov > 0.0 {
                worse_overlap(worst, ov / (2.0 * ri), (id, u64::MAX));
            }
        }
    }
}

/// Whether a force and a torque are finite (their sum is, NaN and infinities propagating).
#[inline(always)]
fn finite(f: &Vec3, tq: &Vec3) -> bool {
    (f[0] + f[1] + f[2] + tq[0] + tq[1] + tq[2]).is_finite()
}

/// FNV-1a, 64 bit.
pub struct Fnv1a(u64);

impl Fnv1a {
    /// A fresh hasher.
    pub fn new() -> Self {
        Fnv1a(0xcbf29ce484222325)
    }
    /// Feeds bytes.
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x100000001b3);
        }
    }
    /// The hash.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

impl Default for Fnv1a {
    fn default() -> Self {
        Self::new()
    }
}

/// The bytes of a process's part of the state (for gathering).
fn encode_state(st: &EngineState, nw: usize) -> Vec<u8> {
    let mut w = Writer::default();
    w.u64(st.particles.len() as u64);
    for (k, q) in st.particles.iter().enumerate() {
        crate::decomp::put_particle(&mut w, q);
        w.vec3(st.force_torque[k].0);
        w.vec3(st.force_torque[k].1);
        w.vec3(st.x_at_build[k]);
        for h in &st.wall_history[k * nw..(k + 1) * nw] {
            w.vec3(*h);
        }
        w.u32(st.pair_history[k].len() as u32);
        for &(id, h) in &st.pair_history[k] {
            w.u64(id);
            w.vec3(h);
        }
        w.u32(st.fast[k] as u32);
    }
    w.0
}

/// The inverse of [`encode_state`]; step, counters and builds are taken from `like`.
fn decode_state(b: &[u8], nw: usize, like: &EngineState) -> EngineState {
    let mut r = Reader::new(b);
    let n = r.u64() as usize;
    let mut st = EngineState {
        particles: Vec::with_capacity(n),
        force_torque: Vec::with_capacity(n),
        x_at_build: Vec::with_capacity(n),
        wall_history: Vec::with_capacity(n * nw),
        pair_history: Vec::with_capacity(n),
        fast: Vec::with_capacity(n),
        ..like.clone_header()
    };
    for _ in 0..n {
        st.particles.push(crate::decomp::get_particle(&mut r));
        let (f, t) = (r.vec3(), r.vec3());
        st.force_torque.push((f, t));
        st.x_at_build.push(r.vec3());
        for _ in 0..nw {
            st.wall_history.push(r.vec3());
        }
        let m = r.u32() as usize;
        st.pair_history
            .push((0..m).map(|_| (r.u64(), r.vec3())).collect());
        st.fast.push(r.u32() != 0);
    }
    st
}

/// The ids of a state's particles listed with the fast skin, sorted.
fn fast_ids(state: &EngineState) -> Vec<u64> {
    let mut ids: Vec<u64> = (0..state.particles.len().min(state.fast.len()))
        .filter(|&k| state.fast[k])
        .map(|k| state.particles[k].id)
        .collect();
    ids.sort_unstable();
    ids
}

impl EngineState {
    /// Step, counters and builds of this state, with no particles.
    fn clone_header(&self) -> EngineState {
        EngineState {
            step: self.step,
            particles: Vec::new(),
            force_torque: Vec::new(),
            x_at_build: Vec::new(),
            wall_history: Vec::new(),
            pair_history: Vec::new(),
            counters: self.counters,
            builds: self.builds,
            fast: Vec::new(),
        }
    }
}

/// Re-balances `d`'s cuts at equal pair-kernel time: each local weighs its chunk's kernel
/// nanoseconds since the last build (`chunk_ns`, chunks of [`CHUNK`] of the `timed`
/// locals then) over the chunk's size, plus an eighth of the process's mean for the work
/// that goes with every particle; a local past the timed chunks (inserted since) weighs
/// the mean. Until every process with locals has timed some (a build right after set-up
/// or a restore), at equal counts. The slots have moved only by the outflow's and the
/// deletions' compaction since the timing, so a local's weight may be a neighbour's
/// (chunks are spatially sorted): the cuts change which process computes what, never a
/// bit of the run.
fn balance_by_time(
    d: &mut Decomposition,
    p: &Particles,
    chunk_ns: &[std::sync::atomic::AtomicU64],
    timed: usize,
    min_width: f64,
) {
    use std::sync::atomic::Ordering::Relaxed;
    let chunks = timed.div_ceil(CHUNK).min(chunk_ns.len());
    let total: u64 = chunk_ns[..chunks].iter().map(|t| t.load(Relaxed)).sum();
    if d.comm.any(p.n_local > 0 && (timed == 0 || total == 0)) {
        d.balance(p, min_width);
        return;
    }
    let mean = total / timed.max(1) as u64;
    let floor = mean / 8 + 1;
    d.balance_weighted(
        p,
        |s| {
            let c = s / CHUNK;
            if c < chunks {
                chunk_ns[c].load(Relaxed) / chunk(c, timed).len() as u64 + floor
            } else {
                mean + floor
            }
        },
        min_width,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wall::{Wall, WallSide};

    /// The vector finiteness test of the integrations answers as the scalar one: for
    /// finite states (huge values, whose sum would overflow, and negative zeros included)
    /// and for a NaN or an infinity in any one component.
    #[test]
    fn the_vector_finiteness_test_is_the_scalar_one() {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            let vector = |x: Vec3, v: Vec3, w: Vec3| {
                // SAFETY: the CPU has AVX2; the loads read three doubles each.
                unsafe {
                    use crate::simd::load3;
                    state_finite_avx2(load3(x.as_ptr()), load3(v.as_ptr()), load3(w.as_ptr()))
                }
            };
            let finite = [[1.0, -2.5, 0.0], [f64::MAX, f64::MAX, -f64::MAX], [-0.0; 3]];
            for x in finite {
                for v in finite {
                    assert!(state_finite(&x, &v, &[3.0; 3]) && vector(x, v, [3.0; 3]));
                }
            }
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for c in 0..9 {
                    let mut s = [[1.0f64; 3]; 3];
                    s[c / 3][c % 3] = bad;
                    assert!(!state_finite(&s[0], &s[1], &s[2]), "{bad} at {c}");
                    assert!(!vector(s[0], s[1], s[2]), "{bad} at {c}");
                }
            }
        }
    }

    /// The kicks' pass with four particles at once (runs of four mobile particles off the
    /// near list) gives the bits of the one-particle formulas: second half-kick with
    /// gravity off the near list, finiteness test, first half-kick and drift, squared
    /// displacement over skin squared and the movers, on a chunk with frozen and near-list
    /// particles, a NaN and an infinity, a NaN displacement and movers in every lane.
    #[test]
    fn the_kicks_of_four_at_once_are_those_of_one() {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            let n = 37;
            let mut unit = crate::shared::unit_numbers(0x9e37_79b9_7f4a_7c15);
            let mut u3 = |s: f64| [0.0; 3].map(|_: f64| s * (unit() - 0.5));
            let kick: Vec<Kick> = (0..n)
                .map(|k| Kick {
                    linear: 1e-3 * (1.0 + k as f64),
                    angular: 2e-2 / (1.0 + k as f64),
                    inv_skin_sq: 1e4 * (1.0 + (k % 5) as f64),
                })
                .collect();
            let frozen: Vec<bool> = (0..n).map(|k| k % 11 == 3 || k == 20).collect();
            let (f, t): (Vec<Vec3>, Vec<Vec3>) = (0..n).map(|_| (u3(1e3), u3(1e2))).unzip();
            let xb: Vec<Vec3> = (0..n).map(|_| u3(1.0)).collect();
            // positions near their build's (movers where the kicks move them far enough)
            let x: Vec<Vec3> = xb
                .iter()
                .enumerate()
                .map(|(k, b)| b.map(|c| c + 0.002 * ((k % 4) as f64 - 1.5)))
                .collect();
            let (v, w): (Vec<Vec3>, Vec<Vec3>) = (0..n).map(|_| (u3(20.0), u3(50.0))).unzip();
            let (f0, x0, v0) = (f.clone(), x.clone(), v.clone());
            let id: Vec<u64> = (0..n as u64).map(|k| 1000 - 7 * k).collect();
            let mass: Vec<f64> = (0..n).map(|k| 0.3 + 0.01 * k as f64).collect();
            let near: Vec<u32> = [2u32, 17, 18, 33].iter().map(|k| k + 100).collect();
            let (g, dt) = ([0.1, -0.2, -981.0], 1e-5);
            // a non-finite component of some particle (of a run of four or not), or none
            let spoiled = [
                (9, 1, 1),
                (13, 0, 2),
                (26, 1, 0),
                (30, 2, 2),
                (12, 0, 0),
                (0, 3, 0),
            ];
            for (k, array, comp) in spoiled {
                let (mut f, mut x, mut v) = (f0.clone(), x0.clone(), v0.clone());
                match array {
                    0 => f[k][comp] = f64::INFINITY,
                    1 => x[k][comp] = f64::NAN,
                    2 => v[k][comp] = f64::NEG_INFINITY,
                    _ => {}
                }
                for fin in [true, false] {
                    for with_body in [true, false] {
                        let body = Body {
                            g,
                            mass: &mass,
                            near: &near,
                            first: 100,
                        };
                        let body = (fin && with_body).then_some(&body);
                        let (mut x1, mut v1, mut w1) = (x.clone(), v.clone(), w.clone());
                        let mut movers = vec![0u32; n];
                        let mut c = Integrand {
                            kick: &kick,
                            frozen: &frozen,
                            f: &f,
                            t: &t,
                            xb: &xb,
                            id: &id,
                            x: &mut x1,
                            v: &mut v1,
                            w: &mut w1,
                        };
                        // SAFETY: the CPU has AVX2.
                        let (bad, got) = unsafe {
                            if fin {
                                kicks_and_drift_avx2::<true>(dt, &mut c, &mut movers, body)
                            } else {
                                kicks_and_drift_avx2::<false>(dt, &mut c, &mut movers, None)
                            }
                        };
                        // the one-particle formulas
                        let (mut x2, mut v2, mut w2) = (x.clone(), v.clone(), w.clone());
                        let (mut bad2, mut moved2, mut list) = (None, 0.0f64, Vec::new());
                        let mut speed2 = 0.0f64;
                        for k in 0..n {
                            if frozen[k] {
                                continue;
                            }
                            let mut fk = f[k];
                            if body.is_some() && !near.contains(&(k as u32 + 100)) {
                                fk = [0, 1, 2].map(|a| fk[a] + mass[k] * g[a]);
                            }
                            let (l, a) = (kick[k].linear, kick[k].angular);
                            if fin {
                                v2[k] = [0, 1, 2].map(|c| v2[k][c] + l * fk[c]);
                                w2[k] = [0, 1, 2].map(|c| w2[k][c] + a * t[k][c]);
                                if !state_finite(&x2[k], &v2[k], &w2[k]) {
                                    bad2 = min_id(bad2, Some(id[k]));
                                }
                            }
                            v2[k] = [0, 1, 2].map(|c| v2[k][c] + l * fk[c]);
                            x2[k] = [0, 1, 2].map(|c| x2[k][c] + dt * v2[k][c]);
                            w2[k] = [0, 1, 2].map(|c| w2[k][c] + a * t[k][c]);
                            let d = [0, 1, 2].map(|c| x2[k][c] - xb[k][c]);
                            let d2 =
                                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * kick[k].inv_skin_sq;
                            moved2 = moved2.max(d2);
                            let s = v2[k];
                            speed2 = speed2.max(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
                            if d2 >= MOVER_NORM || d2.is_nan() {
                                list.push(k as u32);
                            }
                        }
                        let bits = |s: &[Vec3]| {
                            s.iter().flatten().map(|c| c.to_bits()).collect::<Vec<_>>()
                        };
                        assert_eq!(bits(&x1), bits(&x2), "x ({fin}, {with_body})");
                        assert_eq!(bits(&v1), bits(&v2), "v ({fin}, {with_body})");
                        assert_eq!(bits(&w1), bits(&w2), "w ({fin}, {with_body})");
                        assert_eq!(&movers[..got.movers as usize], &list[..]);
                        assert_eq!(got.norm.to_bits(), moved2.to_bits());
                        assert_eq!(got.speed2.to_bits(), speed2.to_bits());
                        assert_eq!(bad, bad2);
                        assert!(list.len() > 8 && list.len() < 30, "{}", list.len());
                        assert_eq!(bad.is_some(), fin && array < 3, "{k} {array} {comp}");
                    }
                }
            }
        }
    }

    /// Grains thrown at the walls of a box (floor, ceiling, left and right) as fast as the
    /// skin allows: the walls applied to the near list of each build give the same state,
    /// bit for bit, as the walls applied to every particle at every step, and the grains do
    /// hit the walls.
    #[test]
    fn the_near_list_of_the_walls_misses_no_contact() {
        let law = ContactParams::paper_cgs();
        let wall = |axis, position, side| Wall {
            axis,
            position,
            side,
            params: law,
        };
        let domain = Domain {
            lo: [0.0, 0.0, 0.0],
            hi: [2.0, 1.0, 2.0],
            periodic: [false, true, false],
            walls: vec![
                wall(2, 0.0, WallSide::Above),
                wall(2, 2.0, WallSide::Below),
                wall(0, 0.0, WallSide::Above),
                wall(0, 2.0, WallSide::Below),
            ],
            outflow: vec![],
        };
        let mut cfg = SimConfig::new(domain, ContactTable::uniform(1, law), 1e-5, 0.01);
        cfg.gravity = [0.0, 0.0, -981.0];
        let mut unit = crate::shared::unit_numbers(0x2545_f491_4f6c_dd1du64);
        let mut parts = Vec::new();
        for id in 0..300u64 {
            let r = 0.04 + 0.02 * unit();
            // speeds up to 400 cm/s: 0.004 cm a step, the skin in under three steps
            let v = [0.0; 3].map(|_: f64| 800.0 * (unit() - 0.5));
            parts.push(ParticleInit {
                id,
                kind: 0,
                radius: r,
                mass: ParticleInit::lammps_mass(r, 2.5),
                x: [0.1 + 1.8 * unit(), unit(), 0.1 + 1.8 * unit()],
                v,
                omega: [0.0; 3],
                frozen: false,
            });
        }
        let mut near = Simulation::new(cfg.clone(), &parts);
        let mut all = Simulation::new(cfg, &parts);
        all.walls_on_all = true;
        let mut touches = 0;
        for _ in 0..600 {
            near.step();
            all.step();
            touches += near.contacts().iter().filter(|c| c.b.is_none()).count();
        }
        assert_eq!(near.checksum(), all.checksum());
        assert!(
            near.neighbor.builds > 20 && touches > 100,
            "{} builds, {touches} wall contacts",
            near.neighbor.builds
        );
    }

    /// A mover's search for its unlisted candidates, its runs of cells cut to the reach's
    /// sphere, finds what a scan of the whole box of cells around it finds: in a flowing
    /// polydisperse bed, periodic across y (images), with fast and slow list skins, for
    /// every local, at the check's reach and at larger ones (scanning more rows; the unit
    /// tests fetch 4 runs ahead, so that every search also scans runs as they come).
    #[test]
    fn a_search_cut_to_its_sphere_finds_what_the_box_finds() {
        let law = ContactParams::paper_cgs();
        let domain = Domain {
            lo: [0.0, 0.0, 0.0],
            hi: [1.2, 0.6, 1.0],
            periodic: [false, true, false],
            walls: vec![Wall {
                axis: 2,
                position: 0.0,
                side: WallSide::Above,
                params: law,
            }],
            outflow: vec![],
        };
        let mut cfg = SimConfig::new(domain, ContactTable::uniform(1, law), 1e-5, 0.01);
        cfg.gravity = [0.0, 0.0, -981.0];
        let mut unit = crate::shared::unit_numbers(0x9e37_79b9_7f4a_7c15u64);
        // a loose lattice of grains of radius 0.04-0.06, half of them thrown fast
        let mut parts = Vec::new();
        for k in 0..11 * 5 * 8 {
            let (ix, iy, iz) = (k % 11, (k / 11) % 5, k / 55);
            let r = 0.04 + 0.02 * unit();
            let fast = k % 2 == 0;
            let v = [0.0; 3].map(|_: f64| if fast { 300.0 * (unit() - 0.5) } else { 0.0 });
            parts.push(ParticleInit {
                id: k as u64,
                kind: 0,
                radius: r,
                mass: ParticleInit::lammps_mass(r, 2.5),
                x: [
                    0.06 + 0.108 * ix as f64 + 0.004 * unit(),
                    0.06 + 0.118 * iy as f64 + 0.004 * unit(),
                    0.06 + 0.118 * iz as f64,
                ],
                v,
                omega: [0.0; 3],
                frozen: false,
            });
        }
        let mut sim = Simulation::new(cfg, &parts);
        let mut compared = 0;
        for _ in 0..3 {
            sim.run(40);
            let (p, nl) = (&sim.particles, &sim.neighbor);
            for i in 0..p.n_local {
                for scale in [1.0, 2.0, 4.0] {
                    let reach = scale * crate::skin_check::candidate_reach(sim.skins[i], sim.s_max);
                    let (mut cut, mut whole) = (Vec::new(), Vec::new());
                    nl.unlisted_near(p, i, sim.l_max, reach, sim.skins[i], &mut cut);
                    let scalar = crate::neighbor::Scan::Scalar;
                    let s_i = sim.skins[i];
                    nl.unlisted_near_with(p, i, sim.l_max, reach, s_i, &mut whole, scalar, false);
                    cut.sort_unstable();
                    whole.sort_unstable();
                    assert_eq!(cut, whole, "local {i}, reach {reach}");
                    compared += !whole.is_empty() as usize;
                }
            }
        }
        let fast = sim.skins.iter().filter(|&&s| s > sim.config.skin).count();
        assert!(
            compared > 1000 && fast > 0 && sim.particles.n_slots() > sim.particles.n_local,
            "{compared} searches with candidates, {fast} fast skins"
        );
    }

    /// The last chunk of a pair loop in parts: no part before the offer, each
    /// part goes once, the last part done is told so, and the merged statistics are the
    /// parts' (contacts summed, the worst overlap kept, the lowest non-finite id).
    #[test]
    fn the_last_chunk_goes_in_parts_once_each() {
        let s = SplitChunk::default();
        for round in 0..2 {
            s.arm();
            assert!(s.take().is_none() && s.result().is_none());
            s.offer(3);
            let mut parts = Vec::new();
            let mut last = Vec::new();
            while let Some((c, k)) = s.take() {
                assert_eq!(c, 3);
                parts.push(k);
                s.merge(&StepStats {
                    max_overlap_fraction: [0.01, 0.03, 0.02, 0.03][k],
                    max_overlap_ids: [(1, 2), (7, 9), (4, 5), (6, 8)][k],
                    nonfinite: [None, Some(40 + round), None, Some(12)][k],
                    contacts: 10 * k + 1,
                });
                last.push(s.part_done());
            }
            assert_eq!(parts, (0..KERNEL_PARTS).collect::<Vec<_>>());
            assert_eq!(last, [false, false, false, true]);
            let (c, st) = s.result().expect("a chunk was split");
            assert_eq!(c, 3);
            assert_eq!(st.contacts, 1 + 11 + 21 + 31);
            assert_eq!(
                (st.max_overlap_fraction, st.max_overlap_ids),
                (0.03, (6, 8))
            );
            assert_eq!(st.nonfinite, Some(12));
        }
    }

    /// The sums over lower partners made in the pair loop: every chunk that writes a
    /// chunk's entries is among its writers (a lattice of several chunks, periodic in all
    /// three axes so that pairs tie the first chunks to the last), and in any order of the
    /// chunks' kernels each chunk of locals is summed once, after all its writers; the
    /// sums the last chunk completes are handed out part by part, each part once.
    #[test]
    fn every_chunk_is_summed_once_after_its_writers() {
        let law = ContactParams::paper_cgs();
        let domain = Domain {
            lo: [0.0, 0.0, 0.0],
            hi: [2.6, 2.6, 2.4],
            periodic: [true, true, true],
            walls: vec![],
            outflow: vec![],
        };
        let cfg = SimConfig::new(domain, ContactTable::uniform(1, law), 1e-5, 0.01);
        let mut parts = Vec::new();
        for k in 0..13 * 13 * 12u64 {
            let (a, b, c) = (k % 13, k / 13 % 13, k / 169);
            let r = 0.099 + 0.001 * ((k * 7919) % 5) as f64 / 5.0;
            parts.push(ParticleInit {
                // ids in an order other than the slots'
                id: (k * 389) % 2028,
                kind: 0,
                radius: r,
                mass: ParticleInit::lammps_mass(r, 2.5),
                x: [
                    0.1 + 0.2 * a as f64,
                    0.1 + 0.2 * b as f64,
                    0.1 + 0.2 * c as f64,
                ],
                v: [1.0, -2.0, 0.5],
                omega: [0.0; 3],
                frozen: false,
            });
        }
        let mut sim = Simulation::new(cfg, &parts);
        for _ in 0..3 {
            sim.step();
        }
        let (nl, p, d) = (&sim.neighbor, &sim.particles, &sim.gather_deps);
        let n = p.n_local;
        let local_chunks = n.div_ceil(CHUNK);
        assert!(local_chunks >= 3 && d.writers.len() == local_chunks);
        let mut far = 0;
        for i in 0..n {
            for q in nl.pair_start[i] as usize..nl.pair_start[i + 1] as usize {
                let j = p.source[nl.partner[q] as usize] as usize;
                let (a, b) = (i / CHUNK, j / CHUNK);
                assert!(d.writes[a].contains(&(b as u32)), "chunk {a} writes {b}");
                far += (a.abs_diff(b) > 1) as usize;
            }
        }
        assert!(
            far > 0,
            "no pair across the periodic faces ties distant chunks"
        );
        for c in 0..local_chunks {
            assert!(d.writes[c].contains(&(c as u32)));
        }
        let orders: [Vec<usize>; 3] = [
            (0..local_chunks).collect(),
            (0..local_chunks).rev().collect(),
            // the even chunks, then the odd ones
            (0..local_chunks)
                .step_by(2)
                .chain((1..local_chunks).step_by(2))
                .collect(),
        ];
        for order in orders {
            d.arm();
            let mut done = vec![false; local_chunks];
            let mut summed = vec![0; local_chunks];
            for &c in &order {
                done[c] = true;
                let last = done.iter().all(|&x| x);
                let mut sums: Vec<usize> = d.completed_by(c).collect();
                for &b in &sums {
                    summed[b] += 1;
                    for (a, w) in d.writes.iter().enumerate().take(local_chunks) {
                        assert!(!w.contains(&(b as u32)) || done[a], "{b} summed before {a}");
                    }
                }
                assert!(d.take_tail().is_none());
                if last {
                    // the last chunk's sums, handed out: every part of each, once
                    assert!(!sums.is_empty());
                    d.hand_out(sums.iter().copied());
                    let mut parts = Vec::new();
                    while let Some(t) = d.take_tail() {
                        parts.push(t);
                    }
                    parts.sort_unstable();
                    sums.sort_unstable();
                    let want: Vec<(usize, usize)> = sums
                        .iter()
                        .flat_map(|&b| (0..GATHER_PARTS).map(move |k| (b, k)))
                        .collect();
                    assert_eq!(parts, want);
                }
            }
            assert_eq!(summed, vec![1; local_chunks]);
        }
    }
}
