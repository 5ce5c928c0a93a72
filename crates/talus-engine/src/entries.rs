//! Where the pairs' force entries live during a pair loop.
//!
//! Every pair writes its `(F, t)` for its partner, which a chunk's sum over lower
//! partners reads once the chunk's last writer is done ([`crate::neighbor::PairForce`],
//! `gather_chunk` in `simulation.rs`). In the lists' own layout (`lower_force`, one entry
//! per lower partner of each local, the whole list long) a million spheres' entries take
//! about 200 MB: every step writes them (a line read from memory before it is written),
//! reads them back and writes them out again, a large part of the pair phase's memory
//! traffic, for values that are dead once summed.
//!
//! An [`EntryPool`] gives each chunk of locals, for one pair loop, a slot of a small pool
//! at the end of `lower_force` instead (the first writer of the chunk takes one); the sum
//! reads the slot, writes zeros back (so that a pair that is apart can leave its entry
//! alone, as in the lists' layout) and returns it. Most chunks are written only by the
//! chunks near them in space, which the loop takes one after the other, so a few dozen
//! slots are in use at a time, and they stay in the caches; a chunk written from far
//! (across a periodic face along the slowest axis, or by other processes' ghosts, whose
//! rows come last) would hold its slot through the loop and keeps the lists' layout.
//! When no slot is free a chunk uses its place in the lists' layout too, so any order of
//! taking chunks is correct. Either place
//! holds zero for every pair that is apart: a slot is zero when taken, and the lists'
//! place of a pair is written with zero whenever the pair stops touching (whatever place
//! its chunk has then) and after a build. The sums are those of the lists' layout entry
//! by entry, so the bits are the same.
//!
//! A loop that keeps the pairs' forces for [`crate::Simulation::contacts`] uses the
//! lists' layout; so does every loop of a system with too few chunks for the pool to be a
//! small part of it.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Mutex;

use crate::neighbor::{NeighborList, PairForce, CHUNK};

/// Most slots of a pool by default (a chunk is written by the chunks within a layer of
/// cells or so on either side, about 15 of them in the 1e6 bed of `talus bench bed`).
const SLOTS: usize = 64;

/// Fewest slots of a pool by default.
const MIN_SLOTS: usize = 8;

/// `log2(CHUNK)`: the chunk of a slot is `slot >> CHUNK_SHIFT`.
pub(crate) const CHUNK_SHIFT: u32 = CHUNK.trailing_zeros();
const _: () = assert!(1 << CHUNK_SHIFT == CHUNK);

/// A chunk's place not decided yet in this loop.
const UNDECIDED: u32 = u32::MAX;
/// A chunk that uses its place in the lists' layout in this loop.
const LISTS: u32 = u32::MAX - 1;

/// The pool, its slots' places, and which chunk has which slot in the current loop.
#[derive(Debug, Default)]
pub(crate) struct EntryPool {
    /// Slots asked for (0: a quarter of the chunks of locals, [`MIN_SLOTS`] to
    /// [`SLOTS`]).
    pub(crate) want_slots: usize,
    /// Slots of the current layout.
    slots: usize,
    /// The list generation, the locals, the slots and the pool's slots the layout was
    /// made for.
    made_for: Option<(u64, usize, usize, usize)>,
    /// Whether the layout has a pool.
    usable: bool,
    /// Index in `lower_force` of the pool's first slot (the lists' entries, and the
    /// sink of pairs with partners on other processes, come before).
    base: usize,
    /// Entries per slot: the most that a chunk of locals receives.
    stride: usize,
    /// Chunks of locals that may take a slot (the whole chunks: a last, partial chunk
    /// shares its number with the first ghosts' slots, whose entries must stay where
    /// the lists put them).
    pooled: usize,
    /// Start of each pooled chunk's entries in the lists' layout.
    first_entry: Vec<u32>,
    /// Per pooled chunk: whether every chunk writing it is a chunk of locals near it
    /// (within half the pool's slots), so that it holds a slot briefly; the others (at
    /// periodic faces written from the opposite face, or written by other processes'
    /// ghosts at the loop's end) keep the lists' layout.
    near: Vec<bool>,
    /// Per chunk of slots (locals and ghosts): what a pair adds to its partner's
    /// `partner_pos` to find its entry in this loop (0: the lists' layout).
    off: Vec<AtomicU32>,
    /// Per pooled chunk: its slot in this loop, [`UNDECIDED`] or [`LISTS`].
    loc: Vec<AtomicU32>,
    /// Free slots, the last returned on top (still in the caches).
    free: Mutex<Vec<u32>>,
    /// Whether the current (or last) loop uses the pool; only then may an `off` entry
    /// be nonzero.
    active: bool,
    /// Loops that used the pool, chunks that got a slot, chunks that found none, so far.
    counts: [u64; 3],
    /// This loop's chunks that got a slot and that found none.
    loop_counts: [std::sync::atomic::AtomicU64; 2],
}

impl EntryPool {
    /// Makes the layout again after a build: the pool's slots appended to `lower_force`
    /// (zero) where the locals have enough chunks. `n_slots`: locals and ghosts.
    /// `writes`: per chunk of owner rows (the locals' chunks first, `local_chunks` of
    /// them), the chunks of locals it writes entries for.
    pub(crate) fn refresh(
        &mut self,
        nl: &mut NeighborList,
        n_local: usize,
        n_slots: usize,
        writes: &[Vec<u32>],
        local_chunks: usize,
    ) {
        // (by default a quarter of the chunks, 8 to 64: the benchmark heap's 69 chunks
        // take 17, the 1e5 and 1e6 beds 64)
        let slots = if self.want_slots == 0 {
            (n_local / CHUNK / 4).clamp(MIN_SLOTS, SLOTS)
        } else {
            self.want_slots
        };
        let key = (nl.generation, n_local, n_slots, slots);
        if self.made_for == Some(key) {
            return;
        }
        // (the lists' entries end where the build left `lower_force`, unless this is the
        // same build's layout made again for other slots, after its pool)
        if self.made_for.map(|k| k.0) != Some(nl.generation) {
            self.base = nl.lower_force.len();
        }
        self.made_for = Some(key);
        self.slots = slots;
        self.pooled = n_local / CHUNK;
        let lower_at = |i: usize| nl.full_start[i] - nl.pair_start[i];
        self.first_entry.clear();
        crate::shared::reserve_roomy(&mut self.first_entry, self.pooled);
        self.first_entry
            .extend((0..self.pooled).map(|b| lower_at(b * CHUNK)));
        self.stride = (0..self.pooled)
            .map(|b| (lower_at((b + 1) * CHUNK) - lower_at(b * CHUNK)) as usize)
            .max()
            .unwrap_or(0);
        // a pool only where it is a small part of the entries
        self.usable = self.pooled >= 2 * slots
            && slots * self.stride <= self.base / 2
            && self.base + slots * self.stride < i32::MAX as usize;
        if self.usable {
            crate::shared::resize_roomy(
                &mut nl.lower_force,
                self.base + slots * self.stride,
                PairForce::default(),
            );
        }
        self.near.clear();
        crate::shared::resize_roomy(&mut self.near, self.pooled, true);
        let span = slots / 2;
        for (c, w) in writes.iter().enumerate() {
            for &b in w {
                let b = b as usize;
                if b < self.pooled && (c >= local_chunks || c.abs_diff(b) > span) {
                    self.near[b] = false;
                }
            }
        }
        let chunks = n_slots / CHUNK + 1;
        if self.off.len() < chunks {
            crate::shared::reserve_roomy(&mut self.off, chunks);
            self.off.resize_with(chunks, || AtomicU32::new(0));
        }
        for o in &self.off {
            o.store(0, Ordering::Relaxed);
        }
        if self.loc.len() < self.pooled {
            crate::shared::reserve_roomy(&mut self.loc, self.pooled);
            self.loc
                .resize_with(self.pooled, || AtomicU32::new(UNDECIDED));
        }
        let free = self.free.get_mut().unwrap_or_else(|e| e.into_inner());
        free.clear();
        free.reserve_exact(slots);
        self.active = false;
    }

    /// Before a pair loop: whether it uses the pool (`pool`, where the layout has one).
    pub(crate) fn arm(&mut self, pool: bool) {
        if self.active {
            // (the last loop's slots)
            for o in &self.off[..self.pooled] {
                o.store(0, Ordering::Relaxed);
            }
        }
        self.active = pool && self.usable;
        if !self.active {
            return;
        }
        for (l, &near) in self.loc[..self.pooled].iter().zip(&self.near) {
            l.store(if near { UNDECIDED } else { LISTS }, Ordering::Relaxed);
        }
        let free = self.free.get_mut().unwrap_or_else(|e| e.into_inner());
        free.clear();
        free.extend((0..self.slots as u32).rev());
        self.counts[0] += 1;
    }

    /// After a pair loop: adds its counts.
    pub(crate) fn close(&mut self) {
        for k in 0..2 {
            self.counts[k + 1] += std::mem::take(self.loop_counts[k].get_mut());
        }
    }

    /// Loops that used the pool, chunks that got a slot in them, chunks that found none.
    pub(crate) fn counts(&self) -> [u64; 3] {
        self.counts
    }

    /// Whether the current loop uses the pool (its sums must then clear the entries they
    /// read).
    #[inline(always)]
    pub(crate) fn active(&self) -> bool {
        self.active
    }

    /// Per chunk of slots, the offsets of the current loop's entries (see `off`).
    pub(crate) fn offsets(&self) -> &[AtomicU32] {
        &self.off
    }

    /// Decides where chunk `b`'s entries go in this loop, if no writer did yet: a free
    /// slot, else the lists' layout. Every writer calls it before writing (acquire: a
    /// writer then sees the offset whoever decided).
    #[inline]
    pub(crate) fn locate(&self, b: usize) {
        if !self.active || b >= self.pooled || self.loc[b].load(Ordering::Acquire) != UNDECIDED {
            return;
        }
        let mut free = self.free.lock().unwrap_or_else(|e| e.into_inner());
        if self.loc[b].load(Ordering::Relaxed) != UNDECIDED {
            return;
        }
        let got = free.pop();
        match got {
            Some(s) => {
                let at = self.base + s as usize * self.stride;
                self.off[b].store(at as u32 - self.first_entry[b], Ordering::Relaxed);
                self.loc[b].store(s, Ordering::Release);
            }
            None => self.loc[b].store(LISTS, Ordering::Release),
        }
        self.loop_counts[got.is_none() as usize].fetch_add(1, Ordering::Relaxed);
    }

    /// What chunk `b`'s entries are shifted by in this loop (its sum's caller saw its
    /// writers done, so the decision).
    #[inline]
    pub(crate) fn offset(&self, b: usize) -> usize {
        self.off
            .get(b)
            .map_or(0, |o| o.load(Ordering::Relaxed) as usize)
    }

    /// Returns chunk `b`'s slot, once its sum read it and cleared it.
    pub(crate) fn release(&self, b: usize) {
        if !self.active || b >= self.pooled {
            return;
        }
        let s = self.loc[b].load(Ordering::Relaxed);
        if s < LISTS {
            self.free.lock().unwrap_or_else(|e| e.into_inner()).push(s);
        }
    }
}
