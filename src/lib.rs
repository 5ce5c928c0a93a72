//! # talus
//!
//! Scenarios, runs, benchmarks and the command line around the engine
//! (`talus-engine`), the file formats (`talus-formats`) and the analysis
//! (`talus-analysis`).

#![warn(missing_docs)]

pub mod alloc_count;
pub mod base;
pub mod bench;
pub mod contact_report;
pub mod insert;
pub mod lammps_io;
pub mod output;
pub mod placement;
pub mod rng;
pub mod run;
pub mod scenario;
pub mod sizes;
