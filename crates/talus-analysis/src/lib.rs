//! Talus analysis.
