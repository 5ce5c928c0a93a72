//! Per-phase wall-clock timers, kept in release builds so every run can say where its
//! time went.

use serde::{Deserialize, Serialize};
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
