//! `--signing-key FILE` of `rcaapf sim`, `rcaapf companion` and `rcaapf fly`: the MAVLink 2
//! signing key, read at the edge ([`rcaapf_mav::signing::SigningKey::parse`]: 64 hex
//! characters, or a passphrase whose SHA-256 is the key, as MAVProxy's `signing setup`).

use std::path::{Path, PathBuf};

use rcaapf_mav::signing::{KeyError, SigningKey};

/// A key file that cannot be used, naming the flag and the file.
#[derive(Debug, thiserror::Error)]
pub enum KeyFileError {
    #[error("--signing-key {}: cannot read: {error}", path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("--signing-key {}: {error}", path.display())]
    Key { path: PathBuf, error: KeyError },
}

/// The key in `path` (its first line).
///
/// # Errors
/// [`KeyFileError`]: an unreadable file, an empty first line, a passphrase that is not
/// printable ASCII.
pub fn load(path: &Path) -> Result<SigningKey, KeyFileError> {
    let text = std::fs::read_to_string(path).map_err(|error| KeyFileError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    SigningKey::parse(&text).map_err(|error| KeyFileError::Key {
        path: path.to_path_buf(),
        error,
    })
}

/// [`load`] of an optional flag.
///
/// # Errors
/// As [`load`].
pub fn load_opt(path: Option<&Path>) -> Result<Option<SigningKey>, KeyFileError> {
    path.map(load).transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_file_errors_name_the_flag_and_the_file() {
        let dir = std::env::temp_dir().join(format!("rcaapf-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let empty = dir.join("empty.key");
        std::fs::write(&empty, "\n").unwrap();
        let e = load(&empty).unwrap_err().to_string();
        assert!(
            e.starts_with("--signing-key ") && e.contains("empty.key") && e.contains("64 hex"),
            "{e}"
        );
        let missing = dir.join("missing.key");
        let e = load(&missing).unwrap_err().to_string();
        assert!(
            e.contains("missing.key") && e.contains("cannot read"),
            "{e}"
        );
        let good = dir.join("good.key");
        std::fs::write(&good, "rcaapf-link-key\n").unwrap();
        assert_eq!(
            load(&good).unwrap(),
            SigningKey::from_passphrase("rcaapf-link-key")
        );
        assert_eq!(load_opt(None).unwrap(), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
