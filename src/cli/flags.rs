//! Value parsers for the numeric flags: a value that is not a finite number in the flag's range
//! is refused by clap, with the flag, the range and the value named
//! (`invalid value 'inf' for '--log-hz <LOG_HZ>': must be a finite number in [0, 1000]`).

/// A finite number in `[lo, hi]`.
pub fn number_in(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s| match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("must be a finite number in [{lo}, {hi}]")),
    }
}

/// A finite number in `(0, hi]`.
pub fn positive_up_to(hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |s| match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= hi => Ok(v),
        _ => Err(format!("must be a finite number in (0, {hi}]")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_outside_the_range_or_not_finite_are_refused_naming_the_range() {
        let p = number_in(0.0, 1000.0);
        assert_eq!(p("0"), Ok(0.0));
        assert_eq!(p("1000"), Ok(1000.0));
        for bad in ["-1", "1000.5", "inf", "nan", "NaN", "1e300", "x", ""] {
            assert_eq!(
                p(bad),
                Err("must be a finite number in [0, 1000]".to_string()),
                "{bad}"
            );
        }
        let q = positive_up_to(1e6);
        assert_eq!(q("0.5"), Ok(0.5));
        for bad in ["0", "-0", "-3", "inf", "nan", "2e6"] {
            assert_eq!(
                q(bad),
                Err("must be a finite number in (0, 1000000]".to_string()),
                "{bad}"
            );
        }
    }
}
