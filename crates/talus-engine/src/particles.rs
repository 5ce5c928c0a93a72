//! The particle store: a struct of arrays, one `Vec` per field.
//!
//! Slots `0..n_local` hold the particles this process integrates ("locals"); slots
//! `n_local..len` hold ghosts: read-only copies of locals (periodic images here, and
//! particles of other sub-domains under domain decomposition). A ghost stores the
//! *unshifted* position of its source and, apart, the image shift it is seen at, so that a
//! pair's separation `(x_i - x_j) - (shift_j - shift_i)` has the same bits whichever copy
//! computes it.
//!
//! Every particle has a stable `id` that is never reused; array indices change whenever
//! particles are sorted, inserted or deleted, so nothing that must survive those (contact
//! history above all) is keyed by index.

use crate::vec3::{Vec3, ZERO};
use serde::{Deserialize, Serialize};

/// Sentinel for "no index".
pub const NONE: u32 = u32::MAX;

/// A particle as handed to [`Particles::push`] and returned by [`Particles::get`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParticleInit {
    /// Stable identifier (unique, never reused).
    pub id: u64,
    /// Material type, 0-based (LAMMPS type minus one).
    pub kind: u32,
    /// Radius (length).
    pub radius: f64,
    /// Mass (mass).
    pub mass: f64,
    /// Position (length).
    pub x: Vec3,
    /// Velocity (length/time).
    pub v: Vec3,
    /// Angular velocity (1/time).
    pub omega: Vec3,
    /// Frozen particles never move and enter the effective mass as in LAMMPS `fix freeze`.
    pub frozen: bool,
}

impl ParticleInit {
    /// The LAMMPS mass of a sphere of this radius and density, evaluated in the order
    /// LAMMPS `read_data` uses (`density * (4 pi / 3 * r * r * r)`), so masses agree bit for bit.
    pub fn lammps_mass(radius: f64, density: f64) -> f64 {
        density * (4.0 * std::f64::consts::PI / 3.0 * radius * radius * radius)
    }
}

/// Particle arrays, field by field.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Particles {
    /// Stable ids.
    pub id: Vec<u64>,
    /// Material type (0-based).
    pub kind: Vec<u32>,
    /// Radius.
    pub radius: Vec<f64>,
    /// Mass.
    pub mass: Vec<f64>,
    /// Position (for ghosts: the source's unshifted position).
    pub x: Vec<Vec3>,
    /// Velocity.
    pub v: Vec<Vec3>,
    /// Angular velocity.
    pub omega: Vec<Vec3>,
    /// Force of the last evaluation (locals only are meaningful).
    pub force: Vec<Vec3>,
    /// Torque of the last evaluation.
    pub torque: Vec<Vec3>,
    /// Frozen flag.
    pub frozen: Vec<bool>,
    /// Image shift a ghost is seen at (zero for locals).
    #[serde(skip)]
    pub shift: Vec<Vec3>,
    /// For a ghost: the slot of its source when the source is local to this process,
    /// [`NONE`] when it belongs to another process. For a local: its own slot.
    #[serde(skip)]
    pub source: Vec<u32>,
    /// For a ghost: the slot its position and velocity are copied from at every step
    /// (its parent: the local source, or the ghost it is an image of), or [`NONE`] for a
    /// ghost received from another process (updated by the exchange). Parents always sit
    /// in lower slots.
    #[serde(skip)]
    pub copy_from: Vec<u32>,
    /// Wall contact history, `n_walls` entries per local particle.
    pub wall_history: Vec<Vec3>,
    /// Number of walls (stride of `wall_history`).
    pub n_walls: usize,
    /// Number of locals (slots `0..n_local`).
    pub n_local: usize,
    /// Position of each local at the last neighbour build (for the skin check).
    #[serde(skip)]
    pub x_at_build: Vec<Vec3>,
    /// Row of the previous neighbour build that each local owned (for carrying contact
    /// history); [`NONE`] for particles inserted since.
    #[serde(skip)]
    pub prev_row: Vec<u32>,
    /// Dense map from id to local slot ([`NONE`] when absent).
    #[serde(skip)]
    pub index_of: Vec<u32>,
    /// The periodic images of ghosts from other processes (and images of those), in slot
    /// order: the only ghosts [`Particles::update_ghosts`] copies (see
    /// [`Particles::data_slot`]).
    #[serde(skip)]
    images_of_remote: Vec<u32>,
    /// Scratch of [`Particles::push_images`]: images per block of slots, then where each
    /// block's go.
    #[serde(skip)]
    image_counts: Vec<usize>,
}

impl Particles {
    /// An empty store for a domain with `n_walls` walls.
    pub fn new(n_walls: usize) -> Self {
        Particles {
            n_walls,
            ..Default::default()
        }
    }

    /// Number of locals.
    pub fn len(&self) -> usize {
        self.n_local
    }

    /// `true` when there is no local particle.
    pub fn is_empty(&self) -> bool {
        self.n_local == 0
    }

    /// Number of slots, ghosts included.
    pub fn n_slots(&self) -> usize {
        self.id.len()
    }

    /// Removes all ghosts.
    pub fn clear_ghosts(&mut self) {
        let n = self.n_local;
        self.id.truncate(n);
        self.kind.truncate(n);
        self.radius.truncate(n);
        self.mass.truncate(n);
        self.x.truncate(n);
        self.v.truncate(n);
        self.omega.truncate(n);
        self.force.truncate(n);
        self.torque.truncate(n);
        self.frozen.truncate(n);
        self.shift.truncate(n);
        self.source.truncate(n);
        self.copy_from.truncate(n);
        self.images_of_remote.clear();
    }

    /// Appends a local particle. Ghosts must have been cleared. Returns its slot.
    pub fn push(&mut self, p: &ParticleInit) -> usize {
        assert_eq!(self.n_slots(), self.n_local, "push with ghosts present");
        let slot = self.n_local;
        self.id.push(p.id);
        self.kind.push(p.kind);
        self.radius.push(p.radius);
        self.mass.push(p.mass);
        self.x.push(p.x);
        self.v.push(p.v);
        self.omega.push(p.omega);
        self.force.push(ZERO);
        self.torque.push(ZERO);
        self.frozen.push(p.frozen);
        self.shift.push(ZERO);
        self.source.push(slot as u32);
        self.copy_from.push(slot as u32);
        self.wall_history
            .extend(std::iter::repeat_n(ZERO, self.n_walls));
        self.x_at_build.push(p.x);
        self.prev_row.push(NONE);
        self.n_local += 1;
        let id = p.id as usize;
        if self.index_of.len() <= id {
            self.index_of.resize(id + 1, NONE);
        }
        assert_eq!(self.index_of[id], NONE, "duplicate particle id {}", p.id);
        self.index_of[id] = slot as u32;
        slot
    }

    /// The local particle in `slot`.
    pub fn get(&self, slot: usize) -> ParticleInit {
        ParticleInit {
            id: self.id[slot],
            kind: self.kind[slot],
            radius: self.radius[slot],
            mass: self.mass[slot],
            x: self.x[slot],
            v: self.v[slot],
            omega: self.omega[slot],
            frozen: self.frozen[slot],
        }
    }

    /// Local slot of particle `id`, if present.
    pub fn slot_of(&self, id: u64) -> Option<usize> {
        match self.index_of.get(id as usize) {
            Some(&s) if s != NONE => Some(s as usize),
            _ => None,
        }
    }

    /// The largest id present plus one (0 when empty).
    pub fn next_free_id(&self) -> u64 {
        self.id[..self.n_local].iter().max().map_or(0, |m| m + 1)
    }

    /// Rebuilds `index_of` from the local ids.
    pub fn rebuild_index(&mut self) {
        for s in self.index_of.iter_mut() {
            *s = NONE;
        }
        for slot in 0..self.n_local {
            let id = self.id[slot] as usize;
            if self.index_of.len() <= id {
                self.index_of.resize(id + 1, NONE);
            }
            self.index_of[id] = slot as u32;
        }
    }

    /// Keeps the locals for which `keep(slot)` is true, preserving their order. Ghosts must
    /// have been cleared. Returns the number removed.
    pub fn retain(&mut self, mut keep: impl FnMut(usize) -> bool) -> usize {
        assert_eq!(self.n_slots(), self.n_local, "retain with ghosts present");
        let n = self.n_local;
        let w = self.n_walls;
        let mut dst = 0;
        for src in 0..n {
            if !keep(src) {
                self.index_of[self.id[src] as usize] = NONE;
                continue;
            }
            if dst != src {
                self.id[dst] = self.id[src];
                self.kind[dst] = self.kind[src];
                self.radius[dst] = self.radius[src];
                self.mass[dst] = self.mass[src];
                self.x[dst] = self.x[src];
                self.v[dst] = self.v[src];
                self.omega[dst] = self.omega[src];
                self.force[dst] = self.force[src];
                self.torque[dst] = self.torque[src];
                self.frozen[dst] = self.frozen[src];
                self.x_at_build[dst] = self.x_at_build[src];
                self.prev_row[dst] = self.prev_row[src];
                for k in 0..w {
                    self.wall_history[dst * w + k] = self.wall_history[src * w + k];
                }
                self.index_of[self.id[dst] as usize] = dst as u32;
            }
            dst += 1;
        }
        self.n_local = dst;
        self.id.truncate(dst);
        self.kind.truncate(dst);
        self.radius.truncate(dst);
        self.mass.truncate(dst);
        self.x.truncate(dst);
        self.v.truncate(dst);
        self.omega.truncate(dst);
        self.force.truncate(dst);
        self.torque.truncate(dst);
        self.frozen.truncate(dst);
        self.x_at_build.truncate(dst);
        self.prev_row.truncate(dst);
        self.wall_history.truncate(dst * w);
        self.shift.truncate(dst);
        self.source.truncate(dst);
        self.copy_from.truncate(dst);
        for (s, c) in self.copy_from.iter_mut().enumerate() {
            *c = s as u32;
        }
        for (s, src) in self.source.iter_mut().enumerate() {
            *src = s as u32;
        }
        n - dst
    }

    /// Reorders the locals so that new slot `k` holds old slot `order[k]`. `scratch` buffers
    /// are reused between calls. Ghosts must have been cleared.
    pub fn permute(&mut self, order: &[u32], scratch: &mut PermuteScratch) {
        assert_eq!(self.n_slots(), self.n_local);
        assert_eq!(order.len(), self.n_local);
        fn apply<T: Copy>(v: &mut Vec<T>, order: &[u32], tmp: &mut Vec<T>) {
            tmp.clear();
            tmp.extend(order.iter().map(|&o| v[o as usize]));
            std::mem::swap(v, tmp);
        }
        apply(&mut self.id, order, &mut scratch.u64s);
        apply(&mut self.kind, order, &mut scratch.u32s);
        apply(&mut self.radius, order, &mut scratch.f64s);
        apply(&mut self.mass, order, &mut scratch.f64s);
        apply(&mut self.x, order, &mut scratch.vecs);
        apply(&mut self.v, order, &mut scratch.vecs);
        apply(&mut self.omega, order, &mut scratch.vecs);
        apply(&mut self.force, order, &mut scratch.vecs);
        apply(&mut self.torque, order, &mut scratch.vecs);
        apply(&mut self.x_at_build, order, &mut scratch.vecs);
        apply(&mut self.frozen, order, &mut scratch.bools);
        apply(&mut self.prev_row, order, &mut scratch.u32s);
        let w = self.n_walls;
        if w > 0 {
            permute_records(&mut self.wall_history, w, order, &mut scratch.bools);
        }
        for (slot, &id) in self.id.iter().enumerate() {
            self.index_of[id as usize] = slot as u32;
        }
    }

    /// Appends a ghost: a copy of local `src` seen at image `shift`.
    pub fn push_ghost(&mut self, src: usize, shift: Vec3) {
        if self.source[src] == NONE {
            self.images_of_remote.push(self.n_slots() as u32);
        }
        self.id.push(self.id[src]);
        self.kind.push(self.kind[src]);
        self.radius.push(self.radius[src]);
        self.mass.push(self.mass[src]);
        self.x.push(self.x[src]);
        self.v.push(self.v[src]);
        self.omega.push(self.omega[src]);
        self.force.push(ZERO);
        self.torque.push(ZERO);
        self.frozen.push(self.frozen[src]);
        self.shift.push(shift);
        self.source.push(self.source[src]);
        self.copy_from.push(src as u32);
    }

    /// Appends the periodic images across axis `a` (box `lo..hi` along it) of the slots
    /// present that lie within `halo` of a face, as [`Particles::push_ghost`] would slot
    /// after slot (the image past `lo`, then the one past `hi`): the same slots in the
    /// same order, counted and then written in parallel over blocks of slots, and the
    /// images of ghosts from other processes listed as it lists them.
    pub fn push_images(&mut self, a: usize, lo: f64, hi: f64, halo: f64) {
        let n = self.n_slots();
        let l = hi - lo;
        // the faces a slot at coordinate `c` (shift included) is imaged across, with the
        // images' shift along `a`, in `push_ghost` order: what the counts and the writes
        // both test
        let faces = move |c: f64| [(c < lo + halo, l), (c >= hi - halo, -l)];
        let block = crate::neighbor::BLOCK;
        let blocks = n.div_ceil(block);
        let mut counts = std::mem::take(&mut self.image_counts);
        crate::awake::map_into(blocks, &mut counts, 0usize, |b| {
            (b * block..((b + 1) * block).min(n))
                .map(|s| {
                    let f = faces(self.x[s][a] + self.shift[s][a]);
                    f[0].0 as usize + f[1].0 as usize
                })
                .sum()
        });
        let mut at = n;
        for c in &mut counts[..blocks] {
            let k = *c;
            *c = at;
            at += k;
        }
        let (total, extra) = (at, at - n);
        self.reserve(extra);
        {
            use crate::shared::SharedMut;
            use std::mem::MaybeUninit;
            // each array's slots and its room past them (written once, with no defaults
            // first: the writes are the cost), taken in with `set_len` below
            fn split<T>(v: &mut Vec<T>, extra: usize) -> (&[T], SharedMut<'_, MaybeUninit<T>>) {
                let n = v.len();
                assert!(v.capacity() >= n + extra);
                let p = v.as_mut_ptr();
                // SAFETY: `0..n` is initialised, `n..n + extra` within the capacity, and the
                // two do not overlap (the standard library's unstable
                // `split_at_spare_mut`).
                unsafe {
                    (
                        std::slice::from_raw_parts(p, n),
                        SharedMut::new(std::slice::from_raw_parts_mut(
                            p.add(n) as *mut MaybeUninit<T>,
                            extra,
                        )),
                    )
                }
            }
            let (head_id, id) = split(&mut self.id, extra);
            let (head_kind, kind) = split(&mut self.kind, extra);
            let (head_radius, radius) = split(&mut self.radius, extra);
            let (head_mass, mass) = split(&mut self.mass, extra);
            let (head_x, x) = split(&mut self.x, extra);
            let (head_v, v) = split(&mut self.v, extra);
            let (head_omega, omega) = split(&mut self.omega, extra);
            let (_, force) = split(&mut self.force, extra);
            let (_, torque) = split(&mut self.torque, extra);
            let (head_frozen, frozen) = split(&mut self.frozen, extra);
            let (head_shift, shift) = split(&mut self.shift, extra);
            let (head_source, source) = split(&mut self.source, extra);
            let (_, copy_from) = split(&mut self.copy_from, extra);
            let starts = &counts[..blocks];
            crate::awake::for_each_index(blocks, |b| {
                let mut g = starts[b] - n;
                for s in b * block..((b + 1) * block).min(n) {
                    for (on, d) in faces(head_x[s][a] + head_shift[s][a]) {
                        if !on {
                            continue;
                        }
                        let mut sh = head_shift[s];
                        sh[a] += d;
                        // SAFETY: block b writes its own images, from `starts[b]` up to
                        // the next block's start.
                        unsafe {
                            id.get_mut(g).write(head_id[s]);
                            kind.get_mut(g).write(head_kind[s]);
                            radius.get_mut(g).write(head_radius[s]);
                            mass.get_mut(g).write(head_mass[s]);
                            x.get_mut(g).write(head_x[s]);
                            v.get_mut(g).write(head_v[s]);
                            omega.get_mut(g).write(head_omega[s]);
                            force.get_mut(g).write(ZERO);
                            torque.get_mut(g).write(ZERO);
                            frozen.get_mut(g).write(head_frozen[s]);
                            shift.get_mut(g).write(sh);
                            source.get_mut(g).write(head_source[s]);
                            copy_from.get_mut(g).write(s as u32);
                        }
                        g += 1;
                    }
                }
                // (every entry of the block's room written: what `set_len` relies on)
                let next = starts.get(b + 1).copied().unwrap_or(total);
                assert_eq!(g + n, next, "images counted and written alike");
            });
        }
        // SAFETY: entries `n..total` of every array were written above (the blocks'
        // images cover them: the counts and the writes test the same `faces`, and each
        // block checked that it filled its room).
        unsafe {
            self.id.set_len(total);
            self.kind.set_len(total);
            self.radius.set_len(total);
            self.mass.set_len(total);
            self.x.set_len(total);
            self.v.set_len(total);
            self.omega.set_len(total);
            self.force.set_len(total);
            self.torque.set_len(total);
            self.frozen.set_len(total);
            self.shift.set_len(total);
            self.source.set_len(total);
            self.copy_from.set_len(total);
        }
        // the images of ghosts from other processes, listed for their updates (as
        // `push_ghost` lists them: an image's source is its parent's)
        if self.source[..n].contains(&NONE) {
            for g in n..total {
                if self.source[g] == NONE {
                    self.images_of_remote.push(g as u32);
                }
            }
        }
        self.image_counts = counts;
    }

    /// Appends a ghost received from another process (no local source).
    pub fn push_remote_ghost(&mut self, q: &ParticleInit) {
        self.id.push(q.id);
        self.kind.push(q.kind);
        self.radius.push(q.radius);
        self.mass.push(q.mass);
        self.x.push(q.x);
        self.v.push(q.v);
        self.omega.push(q.omega);
        self.force.push(ZERO);
        self.torque.push(ZERO);
        self.frozen.push(q.frozen);
        self.shift.push(ZERO);
        self.source.push(NONE);
        self.copy_from.push(NONE);
    }

    /// The slot that holds the current position, velocity and spin of slot `s`: its own
    /// for a local or a ghost from another process (which the decomposition updates every
    /// step) and the images of such a ghost ([`Particles::update_ghosts`]); for a periodic
    /// image of a local, that local (its source). An image's own slot keeps its state of
    /// the build it was made at, and its image shift.
    #[inline(always)]
    pub fn data_slot(&self, s: usize) -> usize {
        match self.source[s] {
            NONE => s,
            src => src as usize,
        }
    }

    /// Copies position, velocity and spin to the periodic images of ghosts from other
    /// processes, in slot order (an image of an image after its parent). The images of
    /// locals are not copied: whatever reads a slot's state between builds reads it at
    /// [`Particles::data_slot`].
    pub fn update_ghosts(&mut self) {
        for &g in &self.images_of_remote {
            let g = g as usize;
            let s = self.copy_from[g] as usize;
            self.x[g] = self.x[s];
            self.v[g] = self.v[s];
            self.omega[g] = self.omega[s];
        }
    }

    /// Makes room in the arrays only locals have (positions at the build, previous rows,
    /// wall histories) for `extra` more locals, with an eighth more when they must grow
    /// (room for the particles that migrate in at a build).
    pub fn reserve_locals(&mut self, extra: usize) {
        let n = self.n_local + extra;
        crate::shared::reserve_roomy(&mut self.x_at_build, n);
        crate::shared::reserve_roomy(&mut self.prev_row, n);
        crate::shared::reserve_roomy(&mut self.wall_history, n * self.n_walls);
    }

    /// Reserves room for `extra` more locals.
    pub fn reserve(&mut self, extra: usize) {
        self.id.reserve(extra);
        self.kind.reserve(extra);
        self.radius.reserve(extra);
        self.mass.reserve(extra);
        self.x.reserve(extra);
        self.v.reserve(extra);
        self.omega.reserve(extra);
        self.force.reserve(extra);
        self.torque.reserve(extra);
        self.frozen.reserve(extra);
        self.shift.reserve(extra);
        self.source.reserve(extra);
        self.copy_from.reserve(extra);
    }

    /// Restores the transient fields (`shift`, `source`, `x_at_build`, `prev_row`,
    /// `index_of`) after deserialisation.
    pub fn restore_transients(&mut self) {
        let n = self.n_local;
        self.shift = vec![ZERO; n];
        self.source = (0..n as u32).collect();
        self.copy_from = (0..n as u32).collect();
        self.x_at_build = self.x.clone();
        self.prev_row = vec![NONE; n];
        self.index_of.clear();
        self.rebuild_index();
    }
}

/// Permutes the records of `w` entries of `v` in place, record `k` taking record
/// `order[k]`, by following the permutation's cycles (`seen`: scratch): the wall
/// histories, `w` entries a particle, need no buffer of their size, which would otherwise
/// grow with the locals of a process at a build.
fn permute_records<T>(v: &mut [T], w: usize, order: &[u32], seen: &mut Vec<bool>) {
    let n = order.len();
    debug_assert_eq!(v.len(), n * w);
    seen.clear();
    seen.resize(n, false);
    for s in 0..n {
        if seen[s] {
            continue;
        }
        // along the cycle from s: record j takes the one at order[j], which the swap brings
        // from k, while the record of s moves on to k
        let mut j = s;
        loop {
            seen[j] = true;
            let k = order[j] as usize;
            if k == s {
                break;
            }
            let (a, b) = (j.min(k), j.max(k));
            let (lo, hi) = v.split_at_mut(b * w);
            lo[a * w..(a + 1) * w].swap_with_slice(&mut hi[..w]);
            j = k;
        }
    }
}

/// Reusable buffers for [`Particles::permute`].
#[derive(Default, Debug)]
pub struct PermuteScratch {
    u64s: Vec<u64>,
    u32s: Vec<u32>,
    f64s: Vec<f64>,
    vecs: Vec<Vec3>,
    bools: Vec<bool>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The records permuted in place are those a gather by the order gives, for records of
    /// one to three entries and orders with long cycles, fixed points and swaps.
    #[test]
    fn records_permuted_in_place_are_the_gathered_ones() {
        let mut seen = Vec::new();
        for n in [0usize, 1, 2, 7, 100] {
            // a scrambled order (a multiplier prime to n), and its cycles broken by swaps
            let mut orders = vec![(0..n as u32).collect::<Vec<_>>()];
            let m = (1..)
                .map(|k| 6 * k + 1)
                .find(|&k| n < 2 || gcd(k, n) == 1)
                .unwrap();
            orders.push((0..n).map(|k| ((k * m + 3) % n.max(1)) as u32).collect());
            let mut swaps: Vec<u32> = (0..n as u32).collect();
            for k in (0..n.saturating_sub(1)).step_by(3) {
                swaps.swap(k, k + 1);
            }
            orders.push(swaps);
            for order in &orders {
                for w in 1..=3 {
                    let v: Vec<u64> = (0..(n * w) as u64).collect();
                    let want: Vec<u64> = order
                        .iter()
                        .flat_map(|&o| v[o as usize * w..(o as usize + 1) * w].to_vec())
                        .collect();
                    let mut got = v.clone();
                    permute_records(&mut got, w, order, &mut seen);
                    assert_eq!(got, want, "n {n}, w {w}, order {order:?}");
                }
            }
        }
    }

    fn gcd(a: usize, b: usize) -> usize {
        if b == 0 {
            a
        } else {
            gcd(b, a % b)
        }
    }

    fn p(id: u64, x: f64) -> ParticleInit {
        ParticleInit {
            id,
            kind: 0,
            radius: 0.05,
            mass: 1.0,
            x: [x, 0.0, 0.0],
            v: ZERO,
            omega: ZERO,
            frozen: false,
        }
    }

    /// The slots' arrays that ghosts fill, for comparisons.
    #[allow(clippy::type_complexity)]
    fn ghost_fields(
        p: &Particles,
    ) -> (
        Vec<u64>,
        Vec<u32>,
        Vec<f64>,
        Vec<Vec3>,
        Vec<Vec3>,
        Vec<Vec3>,
        Vec<bool>,
        Vec<Vec3>,
        Vec<u32>,
        Vec<u32>,
        Vec<u32>,
    ) {
        (
            p.id.clone(),
            p.kind.clone(),
            p.radius.iter().chain(&p.mass).copied().collect(),
            p.x.clone(),
            p.v.iter().chain(&p.omega).copied().collect(),
            p.force.iter().chain(&p.torque).copied().collect(),
            p.frozen.clone(),
            p.shift.clone(),
            p.source.clone(),
            p.copy_from.clone(),
            p.images_of_remote.clone(),
        )
    }

    /// The images of two periodic axes made in parallel blocks are the slots, in the order,
    /// that one `push_ghost` after another makes, with and without a ghost from another
    /// process (whose images are listed for their updates).
    #[test]
    fn images_are_the_pushed_ghosts() {
        let mut rnd = crate::shared::unit_numbers(0x2545_f491_4f6c_dd1d);
        let n = 3 * crate::neighbor::BLOCK + 77;
        let mut base = Particles::new(0);
        for i in 0..n {
            let mut q = p(i as u64 + 1, 0.0);
            q.x = [rnd() * 2.0, rnd(), rnd() * 3.0];
            q.v = [rnd(), rnd(), rnd()];
            q.omega = [rnd(), rnd(), rnd()];
            q.kind = (i % 3) as u32;
            q.mass = 1.0 + rnd();
            q.radius = 0.05 + 0.01 * rnd();
            q.frozen = i % 7 == 0;
            base.push(&q);
        }
        let (lo, hi, halo) = ([0.0, 0.0, 0.0], [2.0, 1.0, 3.0], 0.2);
        for remote in [false, true] {
            let mut a = base.clone();
            if remote {
                let mut q = p(10 * n as u64, 0.0);
                q.x = [0.1, 0.05, 1.0];
                a.push_remote_ghost(&q);
            }
            let mut b = a.clone();
            for ax in [0, 1] {
                a.push_images(ax, lo[ax], hi[ax], halo);
                for s in 0..b.n_slots() {
                    let c = b.x[s][ax] + b.shift[s][ax];
                    let l = hi[ax] - lo[ax];
                    for (on, d) in [(c < lo[ax] + halo, l), (c >= hi[ax] - halo, -l)] {
                        if on {
                            let mut sh = b.shift[s];
                            sh[ax] += d;
                            b.push_ghost(s, sh);
                        }
                    }
                }
            }
            assert!(
                a.n_slots() > n + n / 3,
                "images on both axes and their corners"
            );
            assert_eq!(ghost_fields(&a), ghost_fields(&b), "remote: {remote}");
            assert_eq!(a.images_of_remote.is_empty(), !remote);
        }
    }

    #[test]
    fn retain_and_permute_keep_ids_and_wall_history_together() {
        let mut ps = Particles::new(2);
        for i in 0..5 {
            ps.push(&p(10 + i, i as f64));
            let s = ps.slot_of(10 + i).unwrap();
            ps.wall_history[2 * s] = [i as f64, 0.0, 0.0];
            ps.wall_history[2 * s + 1] = [0.0, i as f64, 0.0];
        }
        assert_eq!(ps.retain(|s| s != 1 && s != 3), 2);
        assert_eq!(ps.id, vec![10, 12, 14]);
        assert_eq!(ps.slot_of(11), None);
        let mut scratch = PermuteScratch::default();
        ps.permute(&[2, 0, 1], &mut scratch);
        assert_eq!(ps.id, vec![14, 10, 12]);
        assert_eq!(ps.x[0][0], 4.0);
        assert_eq!(ps.wall_history[0], [4.0, 0.0, 0.0]);
        assert_eq!(ps.wall_history[1], [0.0, 4.0, 0.0]);
        assert_eq!(ps.wall_history[5], [0.0, 2.0, 0.0]);
        assert_eq!(ps.slot_of(12), Some(2));
    }

    #[test]
    fn lammps_mass_matches_the_read_data_formula() {
        let m = ParticleInit::lammps_mass(0.05, 2.5);
        assert!((m - 1.308996938995747e-3).abs() < 1e-18);
    }
}
