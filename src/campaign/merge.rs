//! Joins the outputs of a campaign's shards ([`crate::campaign::shard`]) into the jobs of the
//! whole campaign, in job order: the CSV and the summary of the unsharded run. Every shard
//! `0..N` must be there once, finished, of the same campaign, version, seed and settings;
//! otherwise nothing is joined.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::campaign::shard::{
    csv_text, read_manifest, read_rows, Manifest, Outputs, Shard, StoreError, Stored,
};

/// Why shards cannot be merged; each names the shard's manifest.
#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("no campaign manifest (*.manifest.json) among the inputs")]
    NoInput,
    #[error("{path}: not a campaign output (give a directory, a *.manifest.json or a *.csv with its manifest beside it)")]
    NotAnOutput { path: PathBuf },
    #[error("{path}: shard {shard}: {field} {found} differs from the first input's {expected}")]
    Mismatch {
        path: PathBuf,
        shard: Shard,
        field: &'static str,
        found: String,
        expected: String,
    },
    #[error("{path}: shard {shard} given twice (also {other})")]
    Duplicate {
        path: PathBuf,
        shard: Shard,
        other: PathBuf,
    },
    #[error("shards missing: {missing} of {count} (0-based)")]
    Missing { missing: String, count: usize },
    #[error("{path}: shard {shard} is unfinished ({done} of {jobs} jobs); run it again to resume")]
    Unfinished {
        path: PathBuf,
        shard: Shard,
        done: usize,
        jobs: usize,
    },
    #[error("{path}: shard {shard}: job {job} does not belong to it or is there twice")]
    ForeignJob {
        path: PathBuf,
        shard: Shard,
        job: usize,
    },
    #[error("{path}: shard {shard}: its CSV does not hold the rows of its rows file")]
    CsvDiffers { path: PathBuf, shard: Shard },
    #[error("the shards hold {found} jobs, the campaign has {expected}")]
    Total { found: usize, expected: usize },
}

/// The manifests named by `inputs`: each a directory (its `*.manifest.json`, sorted), a
/// manifest, or a CSV with its manifest beside it.
///
/// # Errors
/// [`MergeError::NotAnOutput`], an unreadable directory, [`MergeError::NoInput`].
pub fn manifests(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, MergeError> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(crate::campaign::shard::io_err(p))?;
            let mut found: Vec<PathBuf> = rd
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|f| f.to_string_lossy().ends_with(".manifest.json"))
                .collect();
            found.sort();
            out.extend(found);
        } else if p.to_string_lossy().ends_with(".manifest.json") && p.is_file() {
            out.push(p.clone());
        } else {
            let m = Outputs::beside(p).manifest;
            if !m.is_file() {
                return Err(MergeError::NotAnOutput { path: p.clone() });
            }
            out.push(m);
        }
    }
    if out.is_empty() {
        return Err(MergeError::NoInput);
    }
    Ok(out)
}

/// The whole campaign joined from the shards whose manifests are `paths`: the first manifest
/// (as of the whole campaign: no shard, the wall seconds summed) and every job in job order.
/// `draw_of` gives a stored job's draw index (what shards are sliced by); `header` is the
/// campaign's CSV header.
///
/// # Errors
/// [`MergeError`] for a missing, duplicated, unfinished or mismatched shard, or a shard whose
/// files do not agree; nothing is returned then.
pub fn merge<T: DeserializeOwned>(
    paths: &[PathBuf],
    header: &str,
    draw_of: &dyn Fn(&Stored<T>) -> usize,
) -> Result<(Manifest, Vec<Stored<T>>), MergeError> {
    let first_path = paths.first().ok_or(MergeError::NoInput)?;
    let first = read_manifest(first_path)?;
    let count = first.shard.map_or(1, |s| s.count);
    let mut by_index: BTreeMap<usize, (PathBuf, Manifest)> = BTreeMap::new();
    for p in paths {
        let m = read_manifest(p)?;
        let shard = m.shard.unwrap_or(Shard { index: 0, count: 1 });
        let diff = first.differs(&m).map(|(f, a, b)| (f, b, a)).or_else(|| {
            (shard.count != count)
                .then(|| ("shard count", shard.count.to_string(), count.to_string()))
        });
        if let Some((field, found, expected)) = diff {
            return Err(MergeError::Mismatch {
                path: p.clone(),
                shard,
                field,
                found,
                expected,
            });
        }
        if let Some((other, _)) = by_index.get(&shard.index) {
            return Err(MergeError::Duplicate {
                path: p.clone(),
                shard,
                other: other.clone(),
            });
        }
        by_index.insert(shard.index, (p.clone(), m));
    }
    let missing: Vec<String> = (0..count)
        .filter(|k| !by_index.contains_key(k))
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(MergeError::Missing {
            missing: missing.join(", "),
            count,
        });
    }
    let mut all: Vec<Stored<T>> = Vec::new();
    let mut wall_s = 0.0;
    for (index, (path, m)) in &by_index {
        let shard = Shard {
            index: *index,
            count,
        };
        let dir = path.parent().unwrap_or(Path::new("."));
        let out = Outputs::beside(&dir.join(&m.csv_file));
        let items: Vec<Stored<T>> = read_rows(&out.rows)?;
        if !m.complete || items.len() != m.jobs {
            return Err(MergeError::Unfinished {
                path: path.clone(),
                shard,
                done: items.len(),
                jobs: m.jobs,
            });
        }
        let mut items = items;
        items.sort_by_key(|it| it.job);
        let mut seen = HashSet::new();
        if let Some(it) = items
            .iter()
            .find(|it| !shard.owns(draw_of(it)) || !seen.insert(it.job))
        {
            return Err(MergeError::ForeignJob {
                path: path.clone(),
                shard,
                job: it.job,
            });
        }
        let csv =
            std::fs::read_to_string(&out.csv).map_err(crate::campaign::shard::io_err(&out.csv))?;
        if csv != csv_text(header, &items) {
            return Err(MergeError::CsvDiffers {
                path: path.clone(),
                shard,
            });
        }
        wall_s += m.wall_s;
        all.extend(items);
    }
    if all.len() != first.jobs_total {
        return Err(MergeError::Total {
            found: all.len(),
            expected: first.jobs_total,
        });
    }
    all.sort_by_key(|it| it.job);
    let manifest = Manifest {
        shard: None,
        jobs: all.len(),
        complete: true,
        wall_s,
        ..first
    };
    Ok((manifest, all))
}
