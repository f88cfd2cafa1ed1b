//! Reading the input files (scenarios, plans, worlds, settings, localize inputs) with a size
//! limit per kind: a file larger than its limit is refused before it is read, with an error
//! naming its size and the limit (the caller names the file). The limits are far above any
//! valid file of the kind (docs/formats.md, "Size limits").

use std::io::Read;
use std::path::Path;

/// Largest scenario file (TOML) read: 1 MiB.
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;
/// Largest QGroundControl plan read: 64 MiB (65,535 mission items of about 400 bytes each,
/// pretty-printed, take 26 MB).
pub const MAX_PLAN_BYTES: u64 = 64 << 20;
/// Largest world file of `rcaapf plan` read: 4 MiB (1,000 circles and polygon vertices,
/// pretty-printed, take under 200 kB).
pub const MAX_WORLD_BYTES: u64 = 4 << 20;
/// Largest companion settings file read: 1 MiB.
pub const MAX_SETTINGS_BYTES: u64 = 1 << 20;
/// Largest `rcaapf localize` input read: 16 MiB.
pub const MAX_LOCALIZE_BYTES: u64 = 16 << 20;

/// The text of the file at `path`, refused ([`std::io::ErrorKind::InvalidData`]) when it holds
/// more than `max_bytes` bytes or is not UTF-8.
///
/// # Errors
/// The file cannot be opened or read, is too large, or is not UTF-8.
pub fn read_text(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)?
        .take(max_bytes + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        let size = std::fs::metadata(path)
            .map(|m| m.len())
            .unwrap_or(bytes.len() as u64);
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{size} bytes, larger than the {max_bytes} bytes allowed"),
        ));
    }
    String::from_utf8(bytes).map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_over_its_limit_is_refused_naming_its_size_and_the_limit() {
        let dir = std::env::temp_dir().join(format!("rcaapf-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("f.txt");
        std::fs::write(&p, "0123456789").unwrap();
        assert_eq!(read_text(&p, 10).unwrap(), "0123456789");
        let e = read_text(&p, 9).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert_eq!(e.to_string(), "10 bytes, larger than the 9 bytes allowed");
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(read_text(&p, 9).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
