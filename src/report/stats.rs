//! The report's statistics over seeds: mean and standard error, and Welch's
//! t-test for a difference of two means with unequal variances (the
//! defensible test for a handful of seeds per cell, where a normal
//! approximation or eyeballing overlapping error bars is not).
//!
//! The two-sided p-value is the Student t distribution's tail,
//! 2 P(T > |t|) = I_{df / (df + t^2)}(df / 2, 1 / 2), with the regularised
//! incomplete beta function I evaluated by its continued fraction (modified
//! Lentz), to about 1e-12 relative: far below what three to ten seeds can
//! resolve.

/// Mean and standard error (0 for a single value).
pub fn mean_se(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    (mean, (variance(values, mean) / n).sqrt())
}

/// The unbiased sample variance about `mean`.
fn variance(values: &[f64], mean: f64) -> f64 {
    values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (values.len() as f64 - 1.0)
}

/// Welch's t-test of mean(a) - mean(b).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Welch {
    /// mean(a) - mean(b).
    pub difference: f64,
    pub t: f64,
    /// The Welch-Satterthwaite degrees of freedom.
    pub df: f64,
    /// Two-sided.
    pub p: f64,
}

/// Welch's t-test, or `None` where it is undefined: fewer than two values
/// on either side, or no variance on both.
pub fn welch(a: &[f64], b: &[f64]) -> Option<Welch> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let (ma, mb) = (mean_se(a).0, mean_se(b).0);
    let (va, vb) = (variance(a, ma) / a.len() as f64, variance(b, mb) / b.len() as f64);
    let se2 = va + vb;
    if se2 <= 0.0 || !se2.is_finite() {
        return None;
    }
    let t = (ma - mb) / se2.sqrt();
    let df = se2 * se2 / (va * va / (a.len() as f64 - 1.0) + vb * vb / (b.len() as f64 - 1.0));
    Some(Welch {
        difference: ma - mb,
        t,
        df,
        p: two_sided_p(t, df),
    })
}

/// 2 P(T > |t|) for Student's t with `df` degrees of freedom.
pub fn two_sided_p(t: f64, df: f64) -> f64 {
    if t == 0.0 {
        return 1.0;
    }
    regularised_beta(df / (df + t * t), df / 2.0, 0.5).clamp(0.0, 1.0)
}

/// I_x(a, b), the regularised incomplete beta function.
fn regularised_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    // The continued fraction converges fast for x below (a + 1) / (a + b + 2);
    // above it, by the symmetry I_x(a, b) = 1 - I_{1-x}(b, a).
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_fraction(x, a, b) / a
    } else {
        1.0 - front * beta_fraction(1.0 - x, b, a) / b
    }
}

/// The continued fraction of the incomplete beta function (modified Lentz).
fn beta_fraction(x: f64, a: f64, b: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..=300 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < TINY { TINY } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < TINY { TINY } else { c };
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < TINY { TINY } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < TINY { TINY } else { c };
        d = 1.0 / d;
        let step = d * c;
        h *= step;
        if (step - 1.0).abs() < 1e-14 {
            break;
        }
    }
    h
}

/// ln Gamma(x) for x > 0 (Lanczos, g = 7, nine coefficients: 1e-15
/// relative).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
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
        // Reflection: Gamma(x) Gamma(1 - x) = pi / sin(pi x).
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut sum = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        sum += c / (x + i as f64);
    }
    let t = x + G + 0.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + sum.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} against {b}");
    }

    #[test]
    fn the_t_distributions_tails_match_the_tables() {
        // df = 1 is the Cauchy distribution: P(|T| > 1) = 1/2 exactly.
        close(two_sided_p(1.0, 1.0), 0.5, 1e-12);
        // df = 2 has a closed form: 2 P(T > t) = 1 - t / sqrt(2 + t^2).
        for t in [0.3, 1.0, 2.5, 7.0] {
            close(two_sided_p(t, 2.0), 1.0 - t / (2.0 + t * t).sqrt(), 1e-12);
        }
        // The two-sided 5 % points (scipy's t.ppf(0.975, df), norm.ppf).
        close(two_sided_p(12.706_204_736, 1.0), 0.05, 1e-9);
        close(two_sided_p(2.228_138_852, 10.0), 0.05, 1e-9);
        close(two_sided_p(1.959_963_985, 1e9), 0.05, 1e-7);
        // Symmetric in t, 1 at t = 0.
        close(two_sided_p(-2.0, 4.0), two_sided_p(2.0, 4.0), 1e-15);
        assert_eq!(two_sided_p(0.0, 3.0), 1.0);
    }

    #[test]
    fn ln_gamma_matches_factorials_and_the_half_integer() {
        for (n, factorial) in [(1.0, 1.0f64), (2.0, 1.0), (5.0, 24.0), (11.0, 3_628_800.0)] {
            close(ln_gamma(n), factorial.ln(), 1e-12);
        }
        close(ln_gamma(0.5), std::f64::consts::PI.sqrt().ln(), 1e-12);
    }

    #[test]
    fn welchs_test_matches_scipy() {
        // scipy 1.x, stats.ttest_ind(a, b, equal_var=False) on these values:
        // statistic 2.26375885123149, pvalue 0.05973042258007347, df
        // 6.689420499742044.
        let a = [19.8, 20.4, 19.6, 17.8, 18.5, 18.9];
        let b = [15.6, 18.2, 19.3, 16.5, 17.7];
        let w = welch(&a, &b).unwrap();
        close(w.difference, 115.0 / 6.0 - 87.3 / 5.0, 1e-12);
        close(w.t, 2.263_758_851_231_49, 1e-9);
        close(w.df, 6.689_420_499_742_044, 1e-9);
        close(w.p, 0.059_730_422_580_073_47, 1e-9);
        // Swapping the samples flips the sign only.
        let back = welch(&b, &a).unwrap();
        close(back.t, -w.t, 1e-12);
        close(back.p, w.p, 1e-12);
    }

    #[test]
    fn welchs_test_is_undefined_without_spread_or_seeds() {
        assert_eq!(welch(&[1.0], &[2.0, 3.0]), None);
        assert_eq!(welch(&[1.0, 1.0], &[2.0, 2.0]), None);
        // One side without spread is fine.
        assert!(welch(&[1.0, 1.0], &[2.0, 3.0]).is_some());
    }

    #[test]
    fn the_standard_error_is_the_sample_deviation_over_root_n() {
        let (mean, se) = mean_se(&[1.0, 2.0, 3.0, 4.0]);
        close(mean, 2.5, 1e-15);
        close(se, (5.0f64 / 3.0 / 4.0).sqrt(), 1e-15);
        assert_eq!(mean_se(&[7.0]), (7.0, 0.0));
    }
}
