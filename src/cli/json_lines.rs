//! The `--json` and `--samples` files of the campaigns: one JSON object per line.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;

/// A file being written one JSON object per line; errors name the file.
pub struct JsonLines {
    out: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

impl JsonLines {
    /// # Errors
    /// The file cannot be created.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file = std::fs::File::create(path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        Ok(Self {
            out: std::io::BufWriter::new(file),
            path: path.to_path_buf(),
        })
    }

    /// Writes `item` as one line.
    ///
    /// # Errors
    /// The item does not serialise or the file cannot be written.
    pub fn push<T: serde::Serialize>(&mut self, item: &T) -> anyhow::Result<()> {
        serde_json::to_writer(&mut self.out, item)?;
        writeln!(self.out).with_context(|| format!("{}: cannot write", self.path.display()))
    }

    /// Flushes the file.
    ///
    /// # Errors
    /// The file cannot be written.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.out
            .flush()
            .with_context(|| format!("{}: cannot write", self.path.display()))
    }
}

/// Writes `items` to `path`, one JSON object per line.
///
/// # Errors
/// As [`JsonLines`].
pub fn write<T: serde::Serialize>(path: &Path, items: &[T]) -> anyhow::Result<()> {
    let mut f = JsonLines::create(path)?;
    for item in items {
        f.push(item)?;
    }
    f.finish()
}
