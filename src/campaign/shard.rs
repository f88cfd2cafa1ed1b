//! Shards and resumable outputs of a campaign.
//!
//! A shard `K/N` (0-based: `0 <= K < N`) flies the jobs of every draw index `i` with
//! `i % N == K` (the fault campaign's draw index is its run, so a run's forked group stays in
//! one shard; Table 1's is the world's position in the table). Every job is seeded from the
//! campaign seed and its own identity, never from its neighbours, so a shard's rows are the
//! unsharded run's rows for its jobs.
//!
//! Outputs ([`Outputs`]): the CSV; beside it a manifest (JSON: the campaign, the binary's
//! version, the seed, the shard, the settings that define the draws, whether every job is
//! done) and a rows file (JSON lines: each finished job's CSV lines and the exact values its
//! summary needs). Each finished job is appended to both and flushed; a run that finds a
//! manifest of the same campaign resumes: the jobs complete in both files are kept (a torn last
//! line is dropped), the rest fly. When every job is done the CSV is written again in job
//! order, so it is the uninterrupted run's, line for line.

use std::collections::{BTreeMap, HashSet};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The variables a shard is taken from without `--shard`.
pub const SLURM_INDEX: &str = "SLURM_ARRAY_TASK_ID";
pub const SLURM_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
pub const K8S_INDEX: &str = "JOB_COMPLETION_INDEX";
pub const K8S_COUNT: &str = "RCAAPF_SHARD_COUNT";

/// Slice `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Whether draw index `i` belongs to this shard.
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A shard that cannot be read from its flag or its variables.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    #[error("--shard: expected K/N with whole numbers 0 <= K < N (0-based), got {0:?}")]
    Flag(String),
    #[error("--shard {index}/{count}: K is out of range (allowed 0..={max} for N = {count}; 0-based)", max = count - 1)]
    FlagRange { index: usize, count: usize },
    #[error("{var}: expected a whole number, got {value:?}")]
    NotANumber { var: &'static str, value: String },
    #[error("{var}: {value} is out of range (allowed {min}..={max})")]
    OutOfRange {
        var: &'static str,
        value: i64,
        min: i64,
        max: i64,
    },
    #[error("{index_var} is set but {count_var} (the number of shards) is not")]
    NoCount {
        index_var: &'static str,
        count_var: &'static str,
    },
}

fn env_number(
    var: &'static str,
    env: &dyn Fn(&str) -> Option<String>,
) -> Result<Option<i64>, ShardError> {
    match env(var) {
        None => Ok(None),
        Some(v) => v
            .trim()
            .parse::<i64>()
            .map(Some)
            .map_err(|_| ShardError::NotANumber { var, value: v }),
    }
}

fn in_range(var: &'static str, value: i64, min: i64, max: i64) -> Result<usize, ShardError> {
    if (min..=max).contains(&value) {
        Ok(value as usize)
    } else {
        Err(ShardError::OutOfRange {
            var,
            value,
            min,
            max,
        })
    }
}

/// The shard: `flag` (`--shard K/N`) if given; else `SLURM_ARRAY_TASK_ID` of
/// `RCAAPF_SHARD_COUNT` if set, else of `SLURM_ARRAY_TASK_COUNT` (an array `--array=0-(N-1)`;
/// the count variable lets a single task re-submitted as `--array=K` keep its place); else
/// `JOB_COMPLETION_INDEX` of `RCAAPF_SHARD_COUNT`; else none (the whole campaign). `env` reads a
/// variable (`std::env::var(..).ok()` in the CLI).
///
/// # Errors
/// [`ShardError`] naming the flag or the variable and its allowed range.
pub fn resolve(
    flag: Option<&str>,
    env: &dyn Fn(&str) -> Option<String>,
) -> Result<Option<Shard>, ShardError> {
    if let Some(f) = flag {
        let bad = || ShardError::Flag(f.to_string());
        let (k, n) = f.split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        if n == 0 {
            return Err(bad());
        }
        if k >= n {
            return Err(ShardError::FlagRange { index: k, count: n });
        }
        return Ok(Some(Shard { index: k, count: n }));
    }
    let slurm_count = if env(K8S_COUNT).is_some() {
        K8S_COUNT
    } else {
        SLURM_COUNT
    };
    let pairs = [(SLURM_INDEX, slurm_count), (K8S_INDEX, K8S_COUNT)];
    for (index_var, count_var) in pairs {
        let Some(index) = env_number(index_var, env)? else {
            continue;
        };
        let count = env_number(count_var, env)?.ok_or(ShardError::NoCount {
            index_var,
            count_var,
        })?;
        let count = in_range(count_var, count, 1, i64::from(u32::MAX))?;
        let index = in_range(index_var, index, 0, count as i64 - 1)?;
        return Ok(Some(Shard { index, count }));
    }
    Ok(None)
}

/// The three files of a campaign's output.
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    pub csv: PathBuf,
    pub manifest: PathBuf,
    pub rows: PathBuf,
}

impl Outputs {
    /// The outputs of `--csv PATH`: without a shard, PATH and beside it
    /// `PATH.manifest.json`, `PATH.rows.jsonl` (the extension replaced); with shard K/N, PATH is
    /// a directory holding `CAMPAIGN-shard-K-of-N.csv` and its two companions.
    pub fn new(path: &Path, campaign: &str, shard: Option<Shard>) -> Outputs {
        let csv = match shard {
            None => path.to_path_buf(),
            Some(s) => path.join(format!("{campaign}-shard-{}-of-{}.csv", s.index, s.count)),
        };
        Outputs::beside(&csv)
    }

    /// The manifest and rows file beside `csv`.
    pub fn beside(csv: &Path) -> Outputs {
        Outputs {
            csv: csv.to_path_buf(),
            manifest: csv.with_extension("manifest.json"),
            rows: csv.with_extension("rows.jsonl"),
        }
    }
}

/// What a campaign's output holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// `faults` or `table1`.
    pub campaign: String,
    /// The version of the binary that flew it.
    pub version: String,
    pub seed: u64,
    /// The shard, `null` for the whole campaign.
    pub shard: Option<Shard>,
    /// The settings that define the draws (and the summary's settings line).
    pub settings: serde_json::Value,
    /// Jobs of the whole campaign, and of this output.
    pub jobs_total: usize,
    pub jobs: usize,
    /// Every job of this output is in its rows.
    pub complete: bool,
    /// Wall-clock seconds spent flying, summed over the runs that wrote it.
    pub wall_s: f64,
    /// The CSV's file name (beside the manifest).
    pub csv_file: String,
}

impl Manifest {
    /// The fields that must agree for a run to resume this output (or for shards to merge):
    /// the first that differs, as (field, this, other).
    pub fn differs(&self, other: &Manifest) -> Option<(&'static str, String, String)> {
        let s = |v: &dyn std::fmt::Debug| format!("{v:?}");
        [
            ("campaign", s(&self.campaign), s(&other.campaign)),
            ("version", s(&self.version), s(&other.version)),
            ("seed", s(&self.seed), s(&other.seed)),
            (
                "settings",
                self.settings.to_string(),
                other.settings.to_string(),
            ),
            ("jobs_total", s(&self.jobs_total), s(&other.jobs_total)),
        ]
        .into_iter()
        .find(|(_, a, b)| a != b)
    }
}

/// One finished job as stored: its index in the campaign's job list, its CSV lines, the values
/// its summary needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stored<T> {
    pub job: usize,
    pub lines: Vec<String>,
    pub data: T,
}

/// Why an output cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a campaign manifest: {source}")]
    Manifest {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error(
        "{path}: holds another campaign ({field} {found}, this run's {expected}); remove its \
         files or choose another --csv"
    )]
    Mismatch {
        path: PathBuf,
        field: &'static str,
        found: String,
        expected: String,
    },
    #[error("{path}: line {line}: not a stored job ({reason})")]
    Corrupt {
        path: PathBuf,
        line: usize,
        reason: String,
    },
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `text` to `path` through a temporary file beside it and a rename.
pub(crate) fn write_atomic(path: &Path, text: &str) -> Result<(), StoreError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, text).map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))
}

/// Reads a manifest.
pub fn read_manifest(path: &Path) -> Result<Manifest, StoreError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text).map_err(|source| StoreError::Manifest {
        path: path.to_path_buf(),
        source,
    })
}

/// The complete lines of `text` (a last line without its newline is torn and dropped).
fn complete_lines(text: &str) -> impl Iterator<Item = &str> {
    let end = text.rfind('\n').map_or(0, |i| i + 1);
    text[..end].lines()
}

/// Reads a rows file: the complete lines, each one job. A line that does not parse (other than
/// a torn last line) is an error naming the line.
pub fn read_rows<T: DeserializeOwned>(path: &Path) -> Result<Vec<Stored<T>>, StoreError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_err(path)(e)),
    };
    complete_lines(&text)
        .enumerate()
        .map(|(n, line)| {
            serde_json::from_str(line).map_err(|e| StoreError::Corrupt {
                path: path.to_path_buf(),
                line: n + 1,
                reason: e.to_string(),
            })
        })
        .collect()
}

/// The complete lines of a CSV after its header (none for a missing file).
pub fn read_csv_lines(path: &Path) -> Result<Vec<String>, StoreError> {
    match std::fs::read_to_string(path) {
        Ok(t) => Ok(complete_lines(&t).skip(1).map(str::to_string).collect()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(io_err(path)(e)),
    }
}

/// The CSV text of `items` in job order, under `header`.
pub fn csv_text<T>(header: &str, items: &[Stored<T>]) -> String {
    let mut out = String::with_capacity(64 * items.len() + header.len() + 1);
    out.push_str(header);
    out.push('\n');
    for it in items {
        for l in &it.lines {
            out.push_str(l);
            out.push('\n');
        }
    }
    out
}

/// A campaign's output, open for appending finished jobs.
pub struct Store {
    out: Outputs,
    header: String,
    manifest: Mutex<Manifest>,
    files: Mutex<Option<(File, File)>>,
    error: Mutex<Option<StoreError>>,
}

impl Store {
    /// Opens `out` for a campaign described by `manifest` whose jobs are `owned` (job indices):
    /// resumes a matching output (returns its finished jobs, in job order), starts a fresh one
    /// when there is no manifest.
    ///
    /// # Errors
    /// [`StoreError::Mismatch`]: a manifest of another campaign, seed, settings, version or
    /// shard; unreadable or unwritable files; a corrupt rows file.
    pub fn open<T: DeserializeOwned + Serialize>(
        out: Outputs,
        header: &str,
        mut manifest: Manifest,
        owned: &HashSet<usize>,
    ) -> Result<(Store, Vec<Stored<T>>), StoreError> {
        if let Some(dir) = out.csv.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        }
        let mut kept: BTreeMap<usize, Stored<T>> = BTreeMap::new();
        if out.manifest.exists() {
            let old = read_manifest(&out.manifest)?;
            let shard = (
                "shard",
                format!("{:?}", old.shard),
                format!("{:?}", manifest.shard),
            );
            let diff = old
                .differs(&manifest)
                .or((shard.1 != shard.2).then_some(shard));
            if let Some((field, found, expected)) = diff {
                return Err(StoreError::Mismatch {
                    path: out.manifest.clone(),
                    field,
                    found,
                    expected,
                });
            }
            manifest.wall_s = old.wall_s;
            let in_csv: HashSet<String> = read_csv_lines(&out.csv)?.into_iter().collect();
            for it in read_rows::<T>(&out.rows)? {
                if owned.contains(&it.job) && it.lines.iter().all(|l| in_csv.contains(l)) {
                    kept.entry(it.job).or_insert(it);
                }
            }
        }
        let kept: Vec<Stored<T>> = kept.into_values().collect();
        manifest.complete = false;
        write_atomic(&out.manifest, &manifest_text(&manifest)?)?;
        let mut rows = String::new();
        for it in &kept {
            rows.push_str(&row_line(it, &out.rows)?);
        }
        write_atomic(&out.rows, &rows)?;
        write_atomic(&out.csv, &csv_text(header, &kept))?;
        let append = |p: &Path| OpenOptions::new().append(true).open(p).map_err(io_err(p));
        let files = (append(&out.rows)?, append(&out.csv)?);
        Ok((
            Store {
                header: header.to_string(),
                manifest: Mutex::new(manifest),
                files: Mutex::new(Some(files)),
                error: Mutex::new(None),
                out,
            },
            kept,
        ))
    }

    /// Appends a finished job to the rows file and the CSV, each flushed. The first error is
    /// kept for [`Store::finish`]; later jobs are then not written.
    pub fn append<T: Serialize>(&self, item: &Stored<T>) {
        let mut err = self.error.lock().unwrap_or_else(|e| e.into_inner());
        if err.is_some() {
            return;
        }
        let mut files = self.files.lock().unwrap_or_else(|e| e.into_inner());
        let Some((rows, csv)) = files.as_mut() else {
            return;
        };
        let r = row_line(item, &self.out.rows).and_then(|line| {
            rows.write_all(line.as_bytes())
                .and_then(|_| rows.flush())
                .map_err(io_err(&self.out.rows))?;
            let mut text = String::new();
            for l in &item.lines {
                text.push_str(l);
                text.push('\n');
            }
            csv.write_all(text.as_bytes())
                .and_then(|_| csv.flush())
                .map_err(io_err(&self.out.csv))
        });
        if let Err(e) = r {
            *err = Some(e);
        }
    }

    /// Ends the output: `all` (every job, in job order) written again as the CSV, the manifest
    /// marked complete with `wall_s` more seconds.
    ///
    /// # Errors
    /// The first error of [`Store::append`], or of these writes.
    pub fn finish<T>(self, all: &[Stored<T>], wall_s: f64) -> Result<Manifest, StoreError> {
        if let Some(e) = self.error.into_inner().unwrap_or_else(|e| e.into_inner()) {
            return Err(e);
        }
        drop(self.files);
        write_atomic(&self.out.csv, &csv_text(&self.header, all))?;
        let mut m = self
            .manifest
            .into_inner()
            .unwrap_or_else(|e| e.into_inner());
        m.complete = true;
        m.wall_s += wall_s;
        write_atomic(&self.out.manifest, &manifest_text(&m)?)?;
        Ok(m)
    }
}

fn manifest_text(m: &Manifest) -> Result<String, StoreError> {
    serde_json::to_string_pretty(m)
        .map(|t| t + "\n")
        .map_err(|source| StoreError::Manifest {
            path: PathBuf::from("manifest"),
            source,
        })
}

fn row_line<T: Serialize>(item: &Stored<T>, path: &Path) -> Result<String, StoreError> {
    serde_json::to_string(item)
        .map(|t| t + "\n")
        .map_err(|e| StoreError::Corrupt {
            path: path.to_path_buf(),
            line: 0,
            reason: e.to_string(),
        })
}

#[cfg(test)]
mod tests;
