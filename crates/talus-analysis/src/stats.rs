//! Ordinary least squares on a straight line and block standard errors.

/// `y = intercept + slope x` fitted by ordinary least squares.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineFit {
    /// Intercept.
    pub intercept: f64,
    /// Slope.
    pub slope: f64,
    /// Standard error of the intercept (NaN with fewer than 3 points).
    pub intercept_se: f64,
    /// Standard error of the slope (NaN with fewer than 3 points).
    pub slope_se: f64,
    /// Coefficient of determination (NaN when y does not vary).
    pub r2: f64,
    /// Number of points.
    pub n: usize,
}

impl LineFit {
    /// A fit of nothing: all NaN.
    pub fn none() -> Self {
        LineFit {
            intercept: f64::NAN,
            slope: f64::NAN,
            intercept_se: f64::NAN,
            slope_se: f64::NAN,
            r2: f64::NAN,
            n: 0,
        }
    }
}

/// Fits a line through the finite points of `(x, y)`; `None` with fewer than 2 or when x
/// does not vary.
pub fn fit_line(x: &[f64], y: &[f64]) -> Option<LineFit> {
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(&a, &b)| (a, b))
        .collect();
    let n = pts.len();
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / nf;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / nf;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = pts.iter().map(|p| (p.1 - my) * (p.1 - my)).sum();
    if sxx <= 0.0 || sxx <= 1e-300 {
        return None;
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let ssr: f64 = pts
        .iter()
        .map(|p| (p.1 - intercept - slope * p.0).powi(2))
        .sum();
    let (slope_se, intercept_se) = if n > 2 {
        let s2 = ssr / (nf - 2.0);
        ((s2 / sxx).sqrt(), (s2 * (1.0 / nf + mx * mx / sxx)).sqrt())
    } else {
        (f64::NAN, f64::NAN)
    };
    let r2 = if syy > 0.0 { 1.0 - ssr / syy } else { f64::NAN };
    Some(LineFit {
        intercept,
        slope,
        intercept_se,
        slope_se,
        r2,
        n,
    })
}

/// Standard error of the mean of independent block values (NaN with fewer than 2 finite).
pub fn block_stderr(values: &[f64]) -> f64 {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n < 2 {
        return f64::NAN;
    }
    let m = v.iter().sum::<f64>() / n as f64;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n as f64 - 1.0);
    (var / n as f64).sqrt()
}

/// Median of the finite values (NaN if none).
pub fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_line_and_errors() {
        let x = [0.0, 1.0, 2.0, 3.0];
        let y = [1.0, 3.0, 5.0, 7.0];
        let f = fit_line(&x, &y).unwrap();
        assert!((f.slope - 2.0).abs() < 1e-12 && (f.intercept - 1.0).abs() < 1e-12);
        assert!(f.slope_se.abs() < 1e-12 && (f.r2 - 1.0).abs() < 1e-12);
        // known textbook case: residuals +-1 alternating
        let y = [1.0, 2.0, 1.0, 2.0];
        let f = fit_line(&x, &y).unwrap();
        assert!((f.slope - 0.2).abs() < 1e-12);
        // ssr = 0.8, s2 = 0.4, sxx = 5: se = sqrt(0.08)
        assert!((f.slope_se - 0.08f64.sqrt()).abs() < 1e-12);
        assert!(fit_line(&[1.0, 1.0], &[0.0, 1.0]).is_none());
        assert!((block_stderr(&[1.0, 3.0]) - 1.0).abs() < 1e-12);
        assert_eq!(median(&[3.0, 1.0, 2.0, f64::NAN]), 2.0);
    }
}
