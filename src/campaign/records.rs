//! What a campaign stores of each finished job beside its CSV rows: the values its summary is
//! computed from, exact (every `f64` as its IEEE bits), so that a summary recomputed from stored
//! jobs (a resumed run, merged shards) is the one of an uninterrupted run, bit for bit. The CSV
//! holds the same values rounded for reading.

use serde::{Deserialize, Serialize};

use crate::campaign::table1::{PlannerRun, WorldResult};
use crate::plan::Outcome;

/// An `f64` stored as its bits (so NaN and every last digit survive JSON).
pub mod bits {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u64(v.to_bits())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        u64::deserialize(d).map(f64::from_bits)
    }
}

/// An `Option<f64>` stored as its bits or `null`.
pub mod opt_bits {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => s.serialize_some(&x.to_bits()),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<u64>::deserialize(d).map(|o| o.map(f64::from_bits))
    }
}

/// One fault-campaign mission as its summary sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultOutcome {
    /// The fault kind's name ([`crate::campaign::faults::FaultKind::name`]).
    pub kind: String,
    pub run: usize,
    pub recovery: bool,
    #[serde(with = "bits")]
    pub magnitude: f64,
    pub reached_goal: bool,
    pub collision: bool,
    /// The judge's outcome (landed, collision, timeout, ...).
    pub outcome: String,
    #[serde(with = "opt_bits")]
    pub detection_delay_s: Option<f64>,
    #[serde(with = "opt_bits")]
    pub nav_rmse_m: Option<f64>,
    /// Compute time attributed to the mission (s; wall clock).
    #[serde(with = "bits")]
    pub wall_s: f64,
}

impl FaultOutcome {
    /// The first alarm came at or after the onset.
    pub fn detected(&self) -> bool {
        self.detection_delay_s.is_some_and(|d| d >= -1e-6)
    }
    /// The first alarm came before the onset (a false alarm).
    pub fn early_alarm(&self) -> bool {
        self.detection_delay_s.is_some_and(|d| d < -1e-6)
    }
}

/// One planner's run on a Table 1 world, stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannerRecord {
    pub planner: String,
    /// [`Outcome::as_str`].
    pub outcome: String,
    #[serde(with = "bits")]
    pub length_m: f64,
    #[serde(with = "bits")]
    pub compute_ms: f64,
    #[serde(with = "bits")]
    pub min_clearance_m: f64,
}

/// One Table 1 world, stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldRecord {
    pub n_obstacles: usize,
    pub run: usize,
    pub solvable: bool,
    #[serde(with = "opt_bits")]
    pub shortest_m: Option<f64>,
    pub runs: Vec<PlannerRecord>,
}

impl From<&WorldResult> for WorldRecord {
    fn from(w: &WorldResult) -> Self {
        WorldRecord {
            n_obstacles: w.n_obstacles,
            run: w.run,
            solvable: w.solvable,
            shortest_m: w.shortest_m,
            runs: w
                .runs
                .iter()
                .map(|r| PlannerRecord {
                    planner: r.planner.to_string(),
                    outcome: r.outcome.as_str().to_string(),
                    length_m: r.length_m,
                    compute_ms: r.compute_ms,
                    min_clearance_m: r.min_clearance_m,
                })
                .collect(),
        }
    }
}

impl WorldRecord {
    /// The world's result again; `None` for a planner or outcome name this build does not know.
    pub fn to_result(&self) -> Option<WorldResult> {
        let runs = self
            .runs
            .iter()
            .map(|r| {
                let planner = ["paper", "robust"].into_iter().find(|p| *p == r.planner)?;
                let outcome = Outcome::ALL.into_iter().find(|o| o.as_str() == r.outcome)?;
                Some(PlannerRun {
                    planner,
                    outcome,
                    length_m: r.length_m,
                    compute_ms: r.compute_ms,
                    min_clearance_m: r.min_clearance_m,
                })
            })
            .collect::<Option<Vec<_>>>()?;
        Some(WorldResult {
            n_obstacles: self.n_obstacles,
            run: self.run,
            solvable: self.solvable,
            shortest_m: self.shortest_m,
            runs,
        })
    }
}
