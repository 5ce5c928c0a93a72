//! # talus
//!
//! Scenarios, runs, benchmarks and the command line around the engine
//! (`talus-engine`), the file formats (`talus-formats`) and the analysis
//! (`talus-analysis`).

#![warn(missing_docs)]

pub mod bench;
pub mod lammps_io;
