//! # talus-engine
//!
//! The discrete-element core of Talus: spheres with stable ids, LAMMPS-exact granular
//! contact laws (`hertz_history`, `hooke_history`, `hooke`), flat walls, gravity,
//! velocity-Verlet integration with rotation, cell + Verlet neighbour lists with a skin,
//! periodic ghosts, insertion and deletion between steps, and multi-threading (rayon)
//! whose results do not depend on the thread count.
//!
//! The phases of one time step are listed in [`simulation`]. This crate knows nothing of
//! files, scenario formats or command lines.

#![warn(missing_docs)]

pub mod awake;
pub mod comm;
pub mod contact;
pub mod decomp;
pub mod domain;
mod entries;
pub mod neighbor;
mod pair_kernel;
pub mod particles;
pub mod query;
mod shared;
mod simd;
pub mod simulation;
pub mod skin_check;
pub mod timers;
pub mod vec3;
pub mod wall;

pub use awake::KeepAwake;
pub use comm::{Comm, CommRef, Received, Serial, ThreadComm};
pub use contact::{ContactModel, ContactParams};
pub use decomp::{Balance, Decomposition};
pub use domain::{Domain, OutflowRegion};
pub use particles::{ParticleInit, Particles};
pub use query::{Contact, GlobalView, ParticleRecord};
pub use simulation::{
    BlowUp, ContactTable, EngineState, FlowCounters, SimConfig, Simulation, StepStats,
};
pub use skin_check::NeighborCheck;
pub use timers::{ThreadShare, ThreadTally, Timers};
pub use wall::{Wall, WallSide};
