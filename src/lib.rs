//! Talus: scenarios, runs, benchmarks and the command line around the engine.
