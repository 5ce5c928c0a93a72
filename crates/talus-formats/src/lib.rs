//! # talus-formats
//!
//! The files Talus reads and writes, with no dependency on the engine: LAMMPS data files
//! and `dump custom` text, VTU/PVD for ParaView, and the run samples the analysis reads.
//! Errors name the file, line and field ([`FormatError`]).

#![warn(missing_docs)]

pub mod error;
pub mod io;
pub mod lammps;
pub mod samples;
pub mod vtu;

pub use error::{FormatError, Result};
