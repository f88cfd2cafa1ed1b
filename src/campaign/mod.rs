//! Monte Carlo campaigns. [`table1`] reproduces the paper's Table 1 over generated worlds;
//! [`faults`] flies full missions under drawn GPS faults, with and without recovery;
//! [`detection`] sweeps the detection delay against the fault's size; [`nees`] measures
//! whether each estimator's claimed covariance matches its error.
//! [`shard`] slices a campaign into shards and keeps its output resumable, [`merge`] joins the
//! shards again, [`records`] and [`summary`] hold what is kept of each job and what is printed.
//!
//! A campaign is deterministic: each world is drawn from its own `ChaCha8Rng`, seeded from the
//! campaign seed and the world's identity (not from a shared stream), so the thread that happens
//! to run it does not matter. Only the compute times vary from run to run.

#[cfg(feature = "sim")]
pub mod detection;
#[cfg(feature = "sim")]
pub mod faults;
pub mod merge;
#[cfg(feature = "sim")]
pub mod nees;
pub mod records;
pub mod shard;
pub mod summary;
#[cfg(feature = "sim")]
pub mod sweep;
pub mod table1;
