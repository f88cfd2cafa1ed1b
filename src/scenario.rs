//! Scenario files into run configurations: a TOML scenario and the plan it names, read from
//! the scenario's own directory, or the built-in default scenario embedded in the binary.

use std::path::{Path, PathBuf};

use rcaapf_sim::runner::SimConfig;
use rcaapf_sim::scenario::{Scenario, ScenarioError};

/// The built-in default scenario and its plan, embedded in the binary.
pub const DEFAULT_SCENARIO: &str = include_str!("../mission_plans/default.toml");
pub const DEFAULT_PLAN: &str = include_str!("../mission_plans/default.plan");

/// Why a scenario could not become a run configuration; each names the scenario file (or the
/// built-in scenario) and, through [`ScenarioError`], the field and its allowed values.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioFileError {
    /// The embedded default scenario is invalid (a build defect).
    #[error("built-in scenario: {error}")]
    BuiltIn { error: ScenarioError },
    #[error("{}: cannot read: {error}", path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A field, the plan or a parameter of the scenario at `path` is invalid.
    #[error("{}: {error}", path.display())]
    Invalid { path: PathBuf, error: ScenarioError },
}

/// Reads the scenario at `path` (or, with `None`, the built-in default) into its name and run
/// configuration. A file's plan is read relative to the file's directory; a file without a
/// `name` is named after its stem.
///
/// # Errors
/// An unreadable file, or an invalid field, plan or parameter (named, with its file).
pub fn load(path: Option<&Path>) -> Result<(String, SimConfig), ScenarioFileError> {
    let Some(p) = path else {
        let built_in = |error| ScenarioFileError::BuiltIn { error };
        let s = Scenario::parse(DEFAULT_SCENARIO).map_err(built_in)?;
        let cfg = s
            .to_config(|name| {
                if name == "default.plan" {
                    Ok(DEFAULT_PLAN.to_string())
                } else {
                    Err(format!("{name} is not embedded"))
                }
            })
            .map_err(built_in)?;
        return Ok((s.name, cfg));
    };
    let text = crate::files::read_text(p, crate::files::MAX_SCENARIO_BYTES).map_err(|error| {
        ScenarioFileError::Read {
            path: p.to_path_buf(),
            error,
        }
    })?;
    let invalid = |error| ScenarioFileError::Invalid {
        path: p.to_path_buf(),
        error,
    };
    let s = Scenario::parse(&text).map_err(invalid)?;
    let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
    let cfg = s
        .to_config(|name| {
            let plan_path = dir.join(name);
            crate::files::read_text(&plan_path, crate::files::MAX_PLAN_BYTES)
                .map_err(|e| format!("cannot read {}: {e}", plan_path.display()))
        })
        .map_err(invalid)?;
    let name = if s.name.is_empty() {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    } else {
        s.name
    };
    Ok((name, cfg))
}
