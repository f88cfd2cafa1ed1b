//! Distribution tails and CUSUM design formulas the detectors are tuned with.

/// Regularised lower incomplete gamma `P(a, x)` (series for `x < a + 1`, Lentz continued fraction
/// otherwise; Numerical Recipes 6.2).
pub fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let ln_pre = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        let (mut sum, mut term, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..500 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        (sum.ln() + ln_pre).exp().min(1.0)
    } else {
        1.0 - gamma_q_cf(a, x, ln_pre)
    }
}

fn gamma_q_cf(a: f64, x: f64, ln_pre: f64) -> f64 {
    let tiny = 1e-300;
    let mut b = x + 1.0 - a;
    let mut c = 1.0 / tiny;
    let mut d = 1.0 / b;
    let mut h = d;
    for i in 1..500 {
        let an = -(i as f64) * (i as f64 - a);
        b += 2.0;
        d = an * d + b;
        if d.abs() < tiny {
            d = tiny;
        }
        c = b + an / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    (ln_pre + h.ln()).exp()
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, n = 9).
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Upper tail of the chi-square distribution with `dof` degrees of freedom, `P(X > x)`.
pub fn chi2_sf(x: f64, dof: usize) -> f64 {
    let a = dof as f64 / 2.0;
    if x <= 0.0 {
        return 1.0;
    }
    let ln_pre = a * (x / 2.0).ln() - x / 2.0 - ln_gamma(a);
    if x / 2.0 < a + 1.0 {
        1.0 - gamma_p(a, x / 2.0)
    } else {
        gamma_q_cf(a, x / 2.0, ln_pre)
    }
}

/// The `x` with `P(X > x) = p_upper` for a chi-square with `dof` degrees of freedom (bisection on
/// the log tail; accurate to 1e-9 relative, down to `p_upper = 1e-300`).
pub fn chi2_threshold(p_upper: f64, dof: usize) -> f64 {
    let target = p_upper.clamp(1e-300, 1.0).ln();
    let (mut lo, mut hi) = (0.0, 10.0 + 4.0 * dof as f64);
    while chi2_sf(hi, dof).ln() > target {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_sf(mid, dof).ln() > target {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-9 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Siegmund's approximation of the in-control average run length of Page's one-sided CUSUM on
/// unit-variance Gaussian samples with reference `k` and threshold `h` (in sigma):
/// `ARL0 = (exp(2 k h') - 2 k h' - 1) / (2 k^2)`, `h' = h + 1.166`.
pub fn cusum_arl0(k: f64, h: f64) -> f64 {
    let hp = h + 1.166;
    let x = 2.0 * k * hp;
    (x.exp() - x - 1.0) / (2.0 * k * k)
}

/// The CUSUM threshold `h` (sigma) giving an in-control ARL of `arl0` samples for reference `k`.
pub fn cusum_threshold(k: f64, arl0: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    while cusum_arl0(k, hi) < arl0 {
        hi *= 2.0;
    }
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if cusum_arl0(k, mid) < arl0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// The CUSUM detection-delay bound (Lorden 1971): `ln(ARL) / KL` samples with
/// `KL = e^2 / (2 sigma^2)` for a mean shift `e` in noise `sigma`.
pub fn cusum_delay_limit_samples(shift: f64, sigma: f64, arl0: f64) -> f64 {
    let kl = shift * shift / (2.0 * sigma * sigma);
    arl0.ln() / kl
}
