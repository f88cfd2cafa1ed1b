//! GPS permanent faults (from onset to the end of the flight), applied to the receiver's output
//! r~(t) to give what the autopilot receives, r(t). The paper's threat model (section 3.3):
//! an offset r(t) = r~(t) + e, and a delay r(t) = r~(t0) for t0 <= t < t0 + T, then
//! r(t) = r~(t - T). Further kinds: drift/ramp (a spoofer dragging the fix at a rate, or
//! towards a point of its choosing), freeze, dropout, noise increase, intermittent dropout.

use std::collections::VecDeque;
use std::fmt;

use nalgebra::{Vector2, Vector3};
use rand_chacha::ChaCha8Rng;

use crate::sensors::{gauss, GpsSolution};
use crate::time::SimTime;

/// One scheduled fault. `onset_s` is simulation time (s since boot).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GpsFault {
    /// r = r~ + e (NED, m). Velocity untouched.
    Offset {
        onset_s: f64,
        north_m: f64,
        east_m: f64,
        #[serde(default)]
        down_m: f64,
    },
    /// r = r~ + v (t - t0): the fix is dragged at a constant rate (NED, m/s); the reported
    /// velocity carries the same rate, as a consistent spoofer makes it.
    Drift {
        onset_s: f64,
        north_m_s: f64,
        east_m_s: f64,
        #[serde(default)]
        down_m_s: f64,
    },
    /// A velocity ramp: the spoofed fix accelerates away at a = (`north_m_s2`, `east_m_s2`,
    /// `down_m_s2`) until its speed offset reaches `max_speed_m_s`, then drags on at that speed.
    /// Position and velocity consistent: with T = `max_speed_m_s` / |a| and tau = min(t - t0,
    /// T), the velocity offset is a tau and the position offset a tau^2 / 2 + a T (t - t0 - tau).
    Ramp {
        onset_s: f64,
        north_m_s2: f64,
        east_m_s2: f64,
        #[serde(default)]
        down_m_s2: f64,
        max_speed_m_s: f64,
    },
    /// A spoofer steering the vehicle to a point: the fix is dragged at `speed_m_s` away from
    /// the target (the vehicle, correcting the apparent error, flies towards it) until the drag
    /// equals the vehicle's offset from the target at onset.
    DriftToward {
        onset_s: f64,
        target_north_m: f64,
        target_east_m: f64,
        speed_m_s: f64,
    },
    /// r = r~(t0): the fix freezes, velocity included.
    Freeze { onset_s: f64 },
    /// The paper's delay: r = r~(t0) for T = `delay_s`, then r~(t - T).
    Delay { onset_s: f64, delay_s: f64 },
    /// No fix from onset on.
    Dropout { onset_s: f64 },
    /// Extra white noise on position (m) and velocity (sigma/4, m/s), eph unchanged.
    Noise { onset_s: f64, sigma_m: f64 },
    /// Alternating dropout: `off_s` without fix, then `on_s` with it, repeating.
    Intermittent { onset_s: f64, off_s: f64, on_s: f64 },
}

/// Largest ramp acceleration per axis accepted, m/s^2 (1 g).
pub const MAX_RAMP_M_S2: f64 = 10.0;
/// Smallest ramp acceleration accepted (magnitude), m/s^2.
pub const MIN_RAMP_M_S2: f64 = 1e-4;
/// Largest ramp speed accepted, m/s.
pub const MAX_RAMP_SPEED_M_S: f64 = 100.0;

/// The offsets of a velocity ramp `dt_s` after its onset: (position m, velocity m/s), both
/// along `accel_m_s2`, the speed capped at `max_speed_m_s`.
pub fn ramp_offsets(
    accel_m_s2: Vector3<f64>,
    max_speed_m_s: f64,
    dt_s: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let a = accel_m_s2.norm();
    let t_cap_s = max_speed_m_s / a;
    let tau_s = dt_s.min(t_cap_s);
    let vel = accel_m_s2 * tau_s;
    let pos = accel_m_s2 * (0.5 * tau_s * tau_s + t_cap_s * (dt_s - tau_s));
    (pos, vel)
}

/// Latest onset accepted (s of simulation time, 11.6 days): later than any flight.
pub const MAX_ONSET_S: f64 = 1e6;

/// A number as an error shows it: plainly, or in exponent form when very large or small
/// (`1e300`, not three hundred digits).
pub(crate) struct Shown(pub f64);

impl Shown {
    fn of(v: &f64) -> Self {
        Self(*v)
    }
}

impl fmt::Display for Shown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let a = self.0.abs();
        if a.is_finite() && a != 0.0 && !(1e-4..1e15).contains(&a) {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

/// A fault parameter outside its allowed range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{param} must be {allowed}, got {}", Shown::of(.value))]
pub struct FaultParamError {
    pub param: &'static str,
    pub allowed: std::borrow::Cow<'static, str>,
    pub value: f64,
}

impl FaultParamError {
    fn new(param: &'static str, allowed: &'static str, value: f64) -> Self {
        Self {
            param,
            allowed: allowed.into(),
            value,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultParseError {
    #[error("fault {0:?}: expected KIND[:P1,P2,...]@ONSET_S, e.g. offset:20,0@60")]
    Syntax(String),
    #[error("fault {spec:?}: unknown kind {kind:?} (offset, drift, ramp, drift_toward, freeze, delay, dropout, noise, intermittent)")]
    UnknownKind { spec: String, kind: String },
    #[error("fault {spec:?}: {kind} takes {expected} parameters, got {got}")]
    Arity {
        spec: String,
        kind: String,
        expected: &'static str,
        got: usize,
    },
    #[error("fault {spec:?}: {reason}")]
    Invalid {
        spec: String,
        reason: FaultParamError,
    },
}

impl GpsFault {
    pub fn onset_s(&self) -> f64 {
        match *self {
            GpsFault::Offset { onset_s, .. }
            | GpsFault::Drift { onset_s, .. }
            | GpsFault::Ramp { onset_s, .. }
            | GpsFault::DriftToward { onset_s, .. }
            | GpsFault::Freeze { onset_s }
            | GpsFault::Delay { onset_s, .. }
            | GpsFault::Dropout { onset_s }
            | GpsFault::Noise { onset_s, .. }
            | GpsFault::Intermittent { onset_s, .. } => onset_s,
        }
    }

    /// The kind's name as in scenario files and `--fault`.
    pub fn kind_name(&self) -> &'static str {
        match self {
            GpsFault::Offset { .. } => "offset",
            GpsFault::Drift { .. } => "drift",
            GpsFault::Ramp { .. } => "ramp",
            GpsFault::DriftToward { .. } => "drift_toward",
            GpsFault::Freeze { .. } => "freeze",
            GpsFault::Delay { .. } => "delay",
            GpsFault::Dropout { .. } => "dropout",
            GpsFault::Noise { .. } => "noise",
            GpsFault::Intermittent { .. } => "intermittent",
        }
    }

    /// Checks the parameters.
    ///
    /// # Errors
    /// [`FaultParamError`] naming the offending parameter, its value and the allowed range.
    pub fn validate(&self) -> Result<(), FaultParamError> {
        let nums: Vec<(&str, f64)> = match *self {
            GpsFault::Offset {
                onset_s,
                north_m,
                east_m,
                down_m,
            } => vec![
                ("onset_s", onset_s),
                ("north_m", north_m),
                ("east_m", east_m),
                ("down_m", down_m),
            ],
            GpsFault::Drift {
                onset_s,
                north_m_s,
                east_m_s,
                down_m_s,
            } => vec![
                ("onset_s", onset_s),
                ("north_m_s", north_m_s),
                ("east_m_s", east_m_s),
                ("down_m_s", down_m_s),
            ],
            GpsFault::Ramp {
                onset_s,
                north_m_s2,
                east_m_s2,
                down_m_s2,
                max_speed_m_s,
            } => {
                for (param, v) in [
                    ("north_m_s2", north_m_s2),
                    ("east_m_s2", east_m_s2),
                    ("down_m_s2", down_m_s2),
                ] {
                    if !(v.is_finite() && v.abs() <= MAX_RAMP_M_S2) {
                        return Err(FaultParamError::new(param, "in [-10, 10] m/s^2", v));
                    }
                }
                let a = Vector3::new(north_m_s2, east_m_s2, down_m_s2).norm();
                if a < MIN_RAMP_M_S2 {
                    return Err(FaultParamError::new(
                        "acceleration",
                        "at least 1e-4 m/s^2 in magnitude",
                        a,
                    ));
                }
                if !(max_speed_m_s > 0.0 && max_speed_m_s <= MAX_RAMP_SPEED_M_S) {
                    return Err(FaultParamError::new(
                        "max_speed_m_s",
                        "in (0, 100] m/s",
                        max_speed_m_s,
                    ));
                }
                vec![("onset_s", onset_s)]
            }
            GpsFault::DriftToward {
                onset_s,
                target_north_m,
                target_east_m,
                speed_m_s,
            } => {
                if speed_m_s <= 0.0 {
                    return Err(FaultParamError::new("speed_m_s", "> 0", speed_m_s));
                }
                vec![
                    ("onset_s", onset_s),
                    ("target_north_m", target_north_m),
                    ("target_east_m", target_east_m),
                ]
            }
            GpsFault::Freeze { onset_s } | GpsFault::Dropout { onset_s } => {
                vec![("onset_s", onset_s)]
            }
            GpsFault::Delay { onset_s, delay_s } => {
                if !(delay_s > 0.0 && delay_s.is_finite()) {
                    return Err(FaultParamError::new("delay_s", "finite and > 0", delay_s));
                }
                vec![("onset_s", onset_s)]
            }
            GpsFault::Noise { onset_s, sigma_m } => {
                if !(sigma_m >= 0.0 && sigma_m.is_finite()) {
                    return Err(FaultParamError::new("sigma_m", "finite and >= 0", sigma_m));
                }
                vec![("onset_s", onset_s)]
            }
            GpsFault::Intermittent {
                onset_s,
                off_s,
                on_s,
            } => {
                for (param, v) in [("off_s", off_s), ("on_s", on_s)] {
                    if !(v > 0.0 && v.is_finite()) {
                        return Err(FaultParamError::new(param, "finite and > 0", v));
                    }
                }
                vec![("onset_s", onset_s)]
            }
        };
        for (name, v) in nums {
            if !v.is_finite() {
                return Err(FaultParamError::new(name, "a finite number", v));
            }
        }
        if !(0.0..=MAX_ONSET_S).contains(&self.onset_s()) {
            return Err(FaultParamError::new(
                "onset_s",
                "in [0, 1e6] s",
                self.onset_s(),
            ));
        }
        Ok(())
    }

    /// [`Self::validate`], and the periods of an intermittent fault at least one physics step
    /// of a simulation at `physics_hz` (a shorter one could not be simulated).
    ///
    /// # Errors
    /// [`FaultParamError`] naming the offending parameter, its value and the allowed range.
    pub fn validate_at(&self, physics_hz: f64) -> Result<(), FaultParamError> {
        self.validate()?;
        if let GpsFault::Intermittent { off_s, on_s, .. } = *self {
            let step_s = 1.0 / physics_hz;
            for (param, value) in [("off_s", off_s), ("on_s", on_s)] {
                if value < step_s {
                    return Err(FaultParamError {
                        param,
                        allowed: format!(
                            "at least one physics step ({step_s} s at physics_hz {physics_hz}) and finite"
                        )
                        .into(),
                        value,
                    });
                }
            }
        }
        Ok(())
    }

    /// [`Self::parse_cli`], then [`Self::validate_at`] for a simulation at `physics_hz`.
    ///
    /// # Errors
    /// [`FaultParseError`] naming what is wrong.
    pub fn parse_cli_at(spec: &str, physics_hz: f64) -> Result<GpsFault, FaultParseError> {
        let fault = Self::parse_cli(spec)?;
        fault
            .validate_at(physics_hz)
            .map_err(|reason| FaultParseError::Invalid {
                spec: spec.to_string(),
                reason,
            })?;
        Ok(fault)
    }

    /// Parses the command-line form `KIND[:P1,P2,...]@ONSET_S`:
    /// `offset:N,E[,D]`, `drift:VN,VE[,VD]`, `ramp:AN,AE[,AD],VMAX`, `drift_toward:N,E,SPEED`, `freeze`, `delay:T`,
    /// `dropout`, `noise:SIGMA`, `intermittent:OFF,ON`.
    ///
    /// # Errors
    /// [`FaultParseError`] naming what is wrong.
    pub fn parse_cli(spec: &str) -> Result<GpsFault, FaultParseError> {
        let syntax = || FaultParseError::Syntax(spec.to_string());
        let (head, onset) = spec.rsplit_once('@').ok_or_else(syntax)?;
        let onset_s: f64 = onset.trim().parse().map_err(|_| syntax())?;
        let (kind, args) = match head.split_once(':') {
            Some((k, a)) => (
                k.trim(),
                a.split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|_| syntax())?,
            ),
            None => (head.trim(), Vec::new()),
        };
        let arity = |expected: &'static str| FaultParseError::Arity {
            spec: spec.to_string(),
            kind: kind.to_string(),
            expected,
            got: args.len(),
        };
        let a = |i: usize| args.get(i).copied().unwrap_or(0.0);
        let fault = match (kind, args.len()) {
            ("offset", 2 | 3) => GpsFault::Offset {
                onset_s,
                north_m: a(0),
                east_m: a(1),
                down_m: a(2),
            },
            ("offset", _) => return Err(arity("2 or 3")),
            ("drift", 2 | 3) => GpsFault::Drift {
                onset_s,
                north_m_s: a(0),
                east_m_s: a(1),
                down_m_s: a(2),
            },
            ("drift", _) => return Err(arity("2 or 3")),
            ("ramp", 3) => GpsFault::Ramp {
                onset_s,
                north_m_s2: a(0),
                east_m_s2: a(1),
                down_m_s2: 0.0,
                max_speed_m_s: a(2),
            },
            ("ramp", 4) => GpsFault::Ramp {
                onset_s,
                north_m_s2: a(0),
                east_m_s2: a(1),
                down_m_s2: a(2),
                max_speed_m_s: a(3),
            },
            ("ramp", _) => return Err(arity("3 or 4")),
            ("drift_toward", 3) => GpsFault::DriftToward {
                onset_s,
                target_north_m: a(0),
                target_east_m: a(1),
                speed_m_s: a(2),
            },
            ("drift_toward", _) => return Err(arity("3")),
            ("freeze", 0) => GpsFault::Freeze { onset_s },
            ("dropout", 0) => GpsFault::Dropout { onset_s },
            ("freeze" | "dropout", _) => return Err(arity("0")),
            ("delay", 1) => GpsFault::Delay {
                onset_s,
                delay_s: a(0),
            },
            ("noise", 1) => GpsFault::Noise {
                onset_s,
                sigma_m: a(0),
            },
            ("delay" | "noise", _) => return Err(arity("1")),
            ("intermittent", 2) => GpsFault::Intermittent {
                onset_s,
                off_s: a(0),
                on_s: a(1),
            },
            ("intermittent", _) => return Err(arity("2")),
            _ => {
                return Err(FaultParseError::UnknownKind {
                    spec: spec.to_string(),
                    kind: kind.to_string(),
                })
            }
        };
        fault
            .validate()
            .map_err(|reason| FaultParseError::Invalid {
                spec: spec.to_string(),
                reason,
            })?;
        Ok(fault)
    }
}

impl fmt::Display for GpsFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}", self.kind_name(), self.onset_s())
    }
}

#[derive(Debug, Clone)]
enum Memory {
    None,
    /// Freeze: the first solution after onset.
    Frozen(Option<GpsSolution>),
    /// Delay: solutions since onset, oldest first.
    History(VecDeque<GpsSolution>),
    /// DriftToward: the apparent drag direction and its length, fixed at onset.
    Drag {
        dir_ne: Vector2<f64>,
        max_m: f64,
    },
}

#[derive(Debug, Clone)]
struct Active {
    fault: GpsFault,
    memory: Memory,
}

/// Applies a schedule of faults to the receiver's output, in schedule order.
#[derive(Debug, Clone)]
pub struct GpsFaultInjector {
    faults: Vec<Active>,
    rng: ChaCha8Rng,
}

impl GpsFaultInjector {
    pub fn new(faults: Vec<GpsFault>, rng: ChaCha8Rng) -> Self {
        Self {
            faults: faults
                .into_iter()
                .map(|fault| Active {
                    fault,
                    memory: Memory::None,
                })
                .collect(),
            rng,
        }
    }

    pub fn faults(&self) -> impl Iterator<Item = &GpsFault> {
        self.faults.iter().map(|a| &a.fault)
    }

    /// Adds a fault (the MAVLink INJECT_FAILURE path).
    pub fn add(&mut self, fault: GpsFault) {
        self.faults.push(Active {
            fault,
            memory: Memory::None,
        });
    }

    /// Removes every fault (INJECT_FAILURE type "ok").
    pub fn clear(&mut self) {
        self.faults.clear();
    }

    /// The faults active at `now`.
    pub fn active_at(&self, now: SimTime) -> impl Iterator<Item = &GpsFault> {
        let t = now.as_secs_f64();
        self.faults
            .iter()
            .map(|a| &a.fault)
            .filter(move |f| t >= f.onset_s())
    }

    /// Names of the active faults joined by '+', or "none".
    pub fn active_label(&self, now: SimTime) -> String {
        let names: Vec<_> = self.active_at(now).map(|f| f.kind_name()).collect();
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join("+")
        }
    }

    /// r(t) from r~(t). `true_pos_ned_m` is the vehicle's true position (a spoofer that
    /// steers the vehicle tracks it); it is used only by `DriftToward` at onset.
    pub fn apply(
        &mut self,
        nominal: Option<GpsSolution>,
        now: SimTime,
        true_pos_ned_m: &Vector3<f64>,
    ) -> Option<GpsSolution> {
        let t = now.as_secs_f64();
        let mut out = nominal;
        for a in &mut self.faults {
            let t0 = a.fault.onset_s();
            if t < t0 {
                continue;
            }
            let dt = t - t0;
            out = match (&a.fault, &mut a.memory) {
                (
                    GpsFault::Offset {
                        north_m,
                        east_m,
                        down_m,
                        ..
                    },
                    _,
                ) => out.map(|mut s| {
                    s.pos_ned_m += Vector3::new(*north_m, *east_m, *down_m);
                    s
                }),
                (
                    GpsFault::Drift {
                        north_m_s,
                        east_m_s,
                        down_m_s,
                        ..
                    },
                    _,
                ) => out.map(|mut s| {
                    let v = Vector3::new(*north_m_s, *east_m_s, *down_m_s);
                    s.pos_ned_m += v * dt;
                    s.vel_ned_m_s += v;
                    s
                }),
                (
                    GpsFault::Ramp {
                        north_m_s2,
                        east_m_s2,
                        down_m_s2,
                        max_speed_m_s,
                        ..
                    },
                    _,
                ) => out.map(|mut s| {
                    let a = Vector3::new(*north_m_s2, *east_m_s2, *down_m_s2);
                    let (dp, dv) = ramp_offsets(a, *max_speed_m_s, dt);
                    s.pos_ned_m += dp;
                    s.vel_ned_m_s += dv;
                    s
                }),
                (
                    GpsFault::DriftToward {
                        target_north_m,
                        target_east_m,
                        speed_m_s,
                        ..
                    },
                    mem,
                ) => {
                    if matches!(mem, Memory::None) {
                        let away =
                            true_pos_ned_m.xy() - Vector2::new(*target_north_m, *target_east_m);
                        let max_m = away.norm();
                        let dir_ne = if max_m > 1e-9 {
                            away / max_m
                        } else {
                            Vector2::zeros()
                        };
                        *mem = Memory::Drag { dir_ne, max_m };
                    }
                    let Memory::Drag { dir_ne, max_m } = *mem else {
                        unreachable!("set above")
                    };
                    let len = (speed_m_s * dt).min(max_m);
                    let moving = speed_m_s * dt < max_m;
                    out.map(|mut s| {
                        s.pos_ned_m.x += dir_ne.x * len;
                        s.pos_ned_m.y += dir_ne.y * len;
                        if moving {
                            s.vel_ned_m_s.x += dir_ne.x * speed_m_s;
                            s.vel_ned_m_s.y += dir_ne.y * speed_m_s;
                        }
                        s
                    })
                }
                (GpsFault::Freeze { .. }, mem) => {
                    if matches!(mem, Memory::None) {
                        *mem = Memory::Frozen(None);
                    }
                    let Memory::Frozen(frozen) = mem else {
                        unreachable!("set above")
                    };
                    match out {
                        Some(s) => {
                            let f = *frozen.get_or_insert(s);
                            Some(GpsSolution { time: s.time, ..f })
                        }
                        None => None,
                    }
                }
                (GpsFault::Delay { delay_s, .. }, mem) => {
                    if matches!(mem, Memory::None) {
                        *mem = Memory::History(VecDeque::new());
                    }
                    let Memory::History(hist) = mem else {
                        unreachable!("set above")
                    };
                    match out {
                        Some(s) => {
                            hist.push_back(s);
                            let target = SimTime::from_secs_f64((t - delay_s).max(t0));
                            // Latest solution at or before t - T (r~(t0) during the hold).
                            while hist.len() > 1 && hist[1].time <= target {
                                hist.pop_front();
                            }
                            hist.front().map(|old| GpsSolution {
                                time: s.time,
                                ..*old
                            })
                        }
                        None => None,
                    }
                }
                (GpsFault::Dropout { .. }, _) => None,
                (GpsFault::Noise { sigma_m, .. }, _) => {
                    let sig = *sigma_m;
                    let rng = &mut self.rng;
                    out.map(|mut s| {
                        s.pos_ned_m += Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * sig;
                        s.vel_ned_m_s +=
                            Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * (sig / 4.0);
                        s
                    })
                }
                (GpsFault::Intermittent { off_s, on_s, .. }, _) => {
                    let phase = dt % (off_s + on_s);
                    if phase < *off_s {
                        None
                    } else {
                        out
                    }
                }
            };
        }
        out
    }
}

#[cfg(test)]
mod tests;
