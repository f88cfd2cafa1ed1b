//! Flight logs as the detector reads them: the truth CSV of `rcaapf sim --headless --truth-csv`
//! (only its sensed columns) and the records of a MAVLink .tlog.
//!
//! Only sensed quantities are read: IMU, baro, GPS, RSS, and the autopilot's attitude estimate
//! (what a companion gets in MAVLink ATTITUDE); never the truth.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector3};

use crate::localize::Gbs;

/// Why a log could not be read, naming the file and, for a CSV, the line and the field.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The truth CSV could not be read.
    #[error("{}: cannot read the truth CSV", .file.display())]
    ReadCsv {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The .tlog could not be read.
    #[error("{}: cannot read", .file.display())]
    ReadTlog {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The CSV has no header line.
    #[error("{}: empty file (expected a header line)", .file.display())]
    Empty { file: PathBuf },
    /// A column the detector needs is not in the header.
    #[error("{}: line 1: missing column `{column}`", .file.display())]
    MissingColumn { file: PathBuf, column: &'static str },
    /// A row ends before a column the detector needs.
    #[error("{}: line {line}: missing field `{field}`", .file.display())]
    MissingField {
        file: PathBuf,
        line: usize,
        field: &'static str,
    },
    /// A field that is not a number.
    #[error("{}: line {line}: field `{field}`: not a number: {value:?}", .file.display())]
    NotANumber {
        file: PathBuf,
        line: usize,
        field: &'static str,
        value: String,
    },
    /// A number that is not finite or beyond [`MAX_ABS_VALUE`].
    #[error(
        "{}: line {line}: field `{field}`: must be a finite number in [-{MAX_ABS_VALUE}, \
         {MAX_ABS_VALUE}], got {value}",
        .file.display()
    )]
    OutOfRange {
        file: PathBuf,
        line: usize,
        field: &'static str,
        value: f64,
    },
    /// A row without its time.
    #[error("{}: line {line}: field `t_s`: empty", .file.display())]
    EmptyTime { file: PathBuf, line: usize },
    /// A row earlier than the one before it.
    #[error(
        "{}: line {line}: field `t_s`: time goes backwards ({t_s} after {prev_t_s})",
        .file.display()
    )]
    TimeBackwards {
        file: PathBuf,
        line: usize,
        t_s: f64,
        prev_t_s: f64,
    },
    /// A .tlog record that is not a MAVLink frame or runs past the end.
    #[error("{}: {fault}", .file.display())]
    Tlog { file: PathBuf, fault: TlogError },
}

/// A .tlog record that cannot be split off, with its byte offset.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TlogError {
    /// The file ends within a record's timestamp, or right after it.
    #[error("offset {offset}: truncated record")]
    Truncated { offset: usize },
    /// The byte after a timestamp does not start a MAVLink 1 or 2 frame.
    #[error("offset {offset}: 0x{byte:02X} is not the start of a MAVLink frame")]
    NotAFrame { offset: usize, byte: u8 },
    /// The frame's header gives a length beyond the end of the file.
    #[error("offset {offset}: frame runs past the end")]
    PastEnd { offset: usize },
}

/// Reads a truth CSV.
///
/// # Errors
/// [`LogError::ReadCsv`], naming the file.
pub fn read_truth_csv(file: &Path) -> Result<String, LogError> {
    std::fs::read_to_string(file).map_err(|source| LogError::ReadCsv {
        file: file.to_path_buf(),
        source,
    })
}

/// Reads a .tlog, whose frames [`tlog_frames`] splits.
///
/// # Errors
/// [`LogError::ReadTlog`], naming the file.
pub fn read_tlog(file: &Path) -> Result<Vec<u8>, LogError> {
    std::fs::read(file).map_err(|source| LogError::ReadTlog {
        file: file.to_path_buf(),
        source,
    })
}

/// Splits a .tlog into its frames: each record is an 8-byte big-endian timestamp (µs) and one
/// MAVLink frame, whose length its header gives.
///
/// # Errors
/// A record that is not a MAVLink frame or runs past the end, with its byte offset.
pub fn tlog_frames(bytes: &[u8]) -> Result<Vec<&[u8]>, TlogError> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let f = bytes
            .get(i + 8..)
            .filter(|f| !f.is_empty())
            .ok_or(TlogError::Truncated { offset: i })?;
        let len = match f[0] {
            0xFD if f.len() >= 3 => 12 + f[1] as usize + if f[2] & 1 != 0 { 13 } else { 0 },
            0xFE if f.len() >= 2 => 8 + f[1] as usize,
            b => {
                return Err(TlogError::NotAFrame {
                    offset: i + 8,
                    byte: b,
                })
            }
        };
        let frame = f.get(..len).ok_or(TlogError::PastEnd { offset: i + 8 })?;
        out.push(frame);
        i += 8 + len;
    }
    Ok(out)
}

/// Sensed columns the detector needs.
const NEEDED: [&str; 12] = [
    "t_s",
    "gps_north_m",
    "gps_east_m",
    "gps_down_m",
    "gps_valid",
    "imu_ax_m_s2",
    "imu_ay_m_s2",
    "imu_az_m_s2",
    "imu_p_rad_s",
    "imu_q_rad_s",
    "imu_r_rad_s",
    "baro_alt_m",
];

/// A truth CSV with its header read: where each column the detector reads sits.
#[derive(Debug, Clone)]
pub struct TruthCsv<'a> {
    file: &'a Path,
    text: &'a str,
    idx: HashMap<&'static str, usize>,
    /// `rss_gbs<id>_dbm` of each GBS given, when present.
    rss_cols: Vec<(u8, usize)>,
    /// `est_roll_rad,est_pitch_rad,est_yaw_rad`, the autopilot's attitude, when present.
    est_att_cols: Option<(usize, usize, usize)>,
    /// `gps_vn_m_s,gps_ve_m_s,gps_vd_m_s`, when present.
    gps_vel_cols: Option<(usize, usize, usize)>,
    /// `gps_t_s`, the last fix's arrival time, when present.
    gps_t_col: Option<usize>,
}

/// The positions of three columns, when all are present.
fn three(cols: &[&str], a: &str, b: &str, c: &str) -> Option<(usize, usize, usize)> {
    match (
        cols.iter().position(|x| *x == a),
        cols.iter().position(|x| *x == b),
        cols.iter().position(|x| *x == c),
    ) {
        (Some(a), Some(b), Some(c)) => Some((a, b, c)),
        _ => None,
    }
}

impl<'a> TruthCsv<'a> {
    /// Reads the header of `text` (the contents of `file`), with the RSS columns of `gbs`.
    ///
    /// # Errors
    /// [`LogError::Empty`] or [`LogError::MissingColumn`].
    pub fn parse(file: &'a Path, text: &'a str, gbs: &[Gbs]) -> Result<Self, LogError> {
        let Some(header) = text.lines().next() else {
            return Err(LogError::Empty {
                file: file.to_path_buf(),
            });
        };
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut idx = HashMap::new();
        for name in NEEDED {
            let Some(i) = cols.iter().position(|c| *c == name) else {
                return Err(LogError::MissingColumn {
                    file: file.to_path_buf(),
                    column: name,
                });
            };
            idx.insert(name, i);
        }
        let rss_cols = gbs
            .iter()
            .filter_map(|g| {
                cols.iter()
                    .position(|c| *c == format!("rss_gbs{}_dbm", g.id))
                    .map(|i| (g.id, i))
            })
            .collect();
        Ok(Self {
            file,
            text,
            idx,
            rss_cols,
            est_att_cols: three(&cols, "est_roll_rad", "est_pitch_rad", "est_yaw_rad"),
            gps_vel_cols: three(&cols, "gps_vn_m_s", "gps_ve_m_s", "gps_vd_m_s"),
            gps_t_col: cols.iter().position(|c| *c == "gps_t_s"),
        })
    }

    /// Whether the log carries the autopilot's attitude estimate.
    pub fn has_attitude(&self) -> bool {
        self.est_att_cols.is_some()
    }

    /// The rows after the header, blank lines skipped.
    pub fn rows(&self) -> impl Iterator<Item = TruthRow<'_>> {
        self.text
            .lines()
            .enumerate()
            .skip(1)
            .filter(|(_, line)| !line.trim().is_empty())
            .map(|(n, line)| TruthRow {
                csv: self,
                line: n + 1,
                fields: line.split(',').collect(),
            })
    }
}

/// One row of a [`TruthCsv`], its fields read on demand.
#[derive(Debug, Clone)]
pub struct TruthRow<'a> {
    csv: &'a TruthCsv<'a>,
    /// Line number, from 1 (the header).
    pub line: usize,
    fields: Vec<&'a str>,
}

/// Largest magnitude of a number of the truth CSV: far beyond any time (s), position (m), rate
/// or reading of a flight.
pub const MAX_ABS_VALUE: f64 = 1e9;

/// A number the detector can use: finite and within [`MAX_ABS_VALUE`].
fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_ABS_VALUE
}

impl TruthRow<'_> {
    /// The number in column `name` (one of the needed columns), `None` when the field is empty.
    ///
    /// # Errors
    /// [`LogError::MissingField`] or [`LogError::NotANumber`].
    pub fn num(&self, name: &'static str) -> Result<Option<f64>, LogError> {
        let i = self.csv.idx[name];
        let Some(s) = self.fields.get(i) else {
            return Err(LogError::MissingField {
                file: self.csv.file.to_path_buf(),
                line: self.line,
                field: name,
            });
        };
        let s = s.trim();
        if s.is_empty() {
            return Ok(None);
        }
        let v = s.parse::<f64>().map_err(|_| LogError::NotANumber {
            file: self.csv.file.to_path_buf(),
            line: self.line,
            field: name,
            value: s.to_string(),
        })?;
        if !usable(v) {
            return Err(LogError::OutOfRange {
                file: self.csv.file.to_path_buf(),
                line: self.line,
                field: name,
                value: v,
            });
        }
        Ok(Some(v))
    }

    /// The row's time, s.
    ///
    /// # Errors
    /// As [`TruthRow::num`], and [`LogError::EmptyTime`].
    pub fn t_s(&self) -> Result<f64, LogError> {
        self.num("t_s")?.ok_or_else(|| LogError::EmptyTime {
            file: self.csv.file.to_path_buf(),
            line: self.line,
        })
    }

    /// [`LogError::TimeBackwards`] for this row at `t_s`, `dt_s` after the one before.
    pub fn time_backwards(&self, t_s: f64, dt_s: f64) -> LogError {
        LogError::TimeBackwards {
            file: self.csv.file.to_path_buf(),
            line: self.line,
            t_s,
            prev_t_s: t_s - dt_s,
        }
    }

    /// Three needed columns as a vector, `None` when any is empty.
    ///
    /// # Errors
    /// As [`TruthRow::num`], read in order.
    pub fn vec3(
        &self,
        a: &'static str,
        b: &'static str,
        c: &'static str,
    ) -> Result<Option<Vector3<f64>>, LogError> {
        Ok(match (self.num(a)?, self.num(b)?, self.num(c)?) {
            (Some(x), Some(y), Some(z)) => Some(Vector3::new(x, y, z)),
            _ => None,
        })
    }

    /// The optional columns `(a, b, c)` as numbers, when all three parse.
    fn optional3(&self, cols: Option<(usize, usize, usize)>) -> Option<(f64, f64, f64)> {
        let (a, b, c) = cols?;
        let g = |i: usize| {
            self.fields
                .get(i)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| usable(*v))
        };
        match (g(a), g(b), g(c)) {
            (Some(x), Some(y), Some(z)) => Some((x, y, z)),
            _ => None,
        }
    }

    /// The autopilot's attitude estimate (roll, pitch, yaw), when the log has it and the row's
    /// values parse.
    pub fn attitude(&self) -> Option<UnitQuaternion<f64>> {
        self.optional3(self.csv.est_att_cols)
            .map(|(r, p, y)| UnitQuaternion::from_euler_angles(r, p, y))
    }

    /// The last fix's arrival time (s), when the log has the `gps_t_s` column and the row's
    /// value parses as a finite number.
    pub fn gps_fix_t_s(&self) -> Option<f64> {
        let i = self.csv.gps_t_col?;
        self.fields
            .get(i)
            .and_then(|s| s.trim().parse::<f64>().ok())
            .filter(|t| t.is_finite())
    }

    /// The GPS velocity (NED, m/s), when the log has it and the row's values parse.
    pub fn gps_vel_ned_m_s(&self) -> Option<Vector3<f64>> {
        self.optional3(self.csv.gps_vel_cols)
            .map(|(x, y, z)| Vector3::new(x, y, z))
    }

    /// The RSS readings `(gbs id, dBm)` of the row that parse.
    pub fn rss(&self) -> Vec<(u8, f64)> {
        self.csv
            .rss_cols
            .iter()
            .filter_map(|(id, i)| {
                self.fields
                    .get(*i)
                    .and_then(|s| s.trim().parse::<f64>().ok())
                    .filter(|v| usable(*v))
                    .map(|v| (*id, v))
            })
            .collect()
    }
}
