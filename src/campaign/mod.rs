//! Monte Carlo campaigns over generated worlds. [`table1`] reproduces the paper's Table 1.
//!
//! A campaign is deterministic: each world is drawn from its own `ChaCha8Rng`, seeded from the
//! campaign seed and the world's identity (not from a shared stream), so the thread that happens
//! to run it does not matter. Only the compute times vary from run to run.

pub mod table1;
