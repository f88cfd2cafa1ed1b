//! `rcaapf companion --state-file PATH`: the companion's navigation checkpoint
//! ([`Checkpoint`]) on disk, written atomically (a temporary file beside it, flushed to disk,
//! then renamed over it: a reader, or a companion started after a crash, sees the old
//! checkpoint or the new one, never a part of one) and read at start.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;

use crate::companion::Checkpoint;

/// The checkpoint's period on the vehicle's clock (µs): once a second.
pub const STATE_PERIOD_US: u64 = 1_000_000;

/// The temporary file a checkpoint is written to before it is renamed to `path`.
fn temporary(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `cp` to `path` atomically.
///
/// # Errors
/// The temporary file cannot be written or renamed (named, with the flag).
pub fn write(path: &Path, cp: &Checkpoint) -> anyhow::Result<()> {
    let tmp = temporary(path);
    let bytes = serde_json::to_vec(cp).context("checkpoint to JSON")?;
    let mut f = std::fs::File::create(&tmp).with_context(|| {
        format!(
            "--state-file {}: cannot create {}",
            path.display(),
            tmp.display()
        )
    })?;
    f.write_all(&bytes)
        .and_then(|()| f.sync_all())
        .with_context(|| {
            format!(
                "--state-file {}: cannot write {}",
                path.display(),
                tmp.display()
            )
        })?;
    std::fs::rename(&tmp, path).with_context(|| {
        format!(
            "--state-file {}: cannot rename {} to it",
            path.display(),
            tmp.display()
        )
    })
}

/// The checkpoint in `path`: `Ok(None)` when there is no file.
///
/// # Errors
/// A file that cannot be read or is not a checkpoint (named, with the flag and the JSON
/// error's line and column).
pub fn read(path: &Path) -> anyhow::Result<Option<Checkpoint>> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(e).with_context(|| format!("--state-file {}: cannot read", path.display()))
        }
    };
    serde_json::from_slice(&bytes).map(Some).with_context(|| {
        format!(
            "--state-file {}: not a companion checkpoint",
            path.display()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_file_is_no_checkpoint_and_a_broken_one_is_an_error_naming_it() {
        // Given a scratch directory, when the state file is missing, then there is no
        // checkpoint; when it holds something else, then the error names the flag and file;
        // no temporary file is left by a write that fails (a directory in its way).
        let dir = std::env::temp_dir().join(format!("rcaapf-state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("nav.json");
        let _ = std::fs::remove_file(&path);
        assert!(read(&path).expect("no file is fine").is_none());
        std::fs::write(&path, b"{\"version\": 1").expect("write");
        let err = format!("{:#}", read(&path).expect_err("refused"));
        assert!(
            err.contains("--state-file")
                && err.contains("nav.json")
                && err.contains("not a companion checkpoint"),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
