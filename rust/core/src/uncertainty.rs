//! Cell uncertainty and target strength (SPEC section 4, the paper's eqs.):
//! `eta(t) = 1 - exp(-(t - t') / tau)`, `t'` the last scan; never scanned is 1.
//! A last-scan time of `-inf` stands for "never", which makes the same
//! formulas give 1 without a special case.

use serde::{Deserialize, Serialize};

/// The last-scan time of something never scanned.
pub const NEVER: f64 = f64::NEG_INFINITY;

/// `1 - exp(-(t - last) / tau)`: cell uncertainty or target strength at `t`.
#[inline]
pub fn eta(t: f64, last: f64, tau: f64) -> f64 {
    1.0 - decay(t, last, tau)
}

/// `exp(-(t - last) / tau)`, 0 for never scanned.
#[inline]
pub fn decay(t: f64, last: f64, tau: f64) -> f64 {
    (-(t - last) / tau).exp()
}

/// Exact integrals of `eta` and `eta^2` over `[t0, t1]` with no scan inside.
///
/// With `e(s) = exp(-(s - last) / tau)`: `int eta = (t1 - t0) - tau (e0 - e1)` and
/// `int eta^2 = (t1 - t0) - 2 tau (e0 - e1) + tau / 2 (e0^2 - e1^2)`.
pub fn eta_integrals(t0: f64, t1: f64, last: f64, tau: f64) -> (f64, f64) {
    eta_integrals_from_decays(t1 - t0, decay(t0, last, tau), decay(t1, last, tau), tau)
}

/// [`eta_integrals`] from the decays `e0`, `e1` at the ends of an interval of length `span`.
#[inline]
pub fn eta_integrals_from_decays(span: f64, e0: f64, e1: f64, tau: f64) -> (f64, f64) {
    let first = span - tau * (e0 - e1);
    let second = span - 2.0 * tau * (e0 - e1) + 0.5 * tau * (e0 * e0 - e1 * e1);
    (first, second)
}

/// Last-scan times of every cell of a grid: the global map or one agent's `U_i`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanMap {
    pub last_scan: Vec<f64>,
}

impl ScanMap {
    pub fn new(cells: usize) -> Self {
        ScanMap {
            last_scan: vec![NEVER; cells],
        }
    }

    pub fn reset(&mut self) {
        self.last_scan.fill(NEVER);
    }

    pub fn eta(&self, cell: usize, t: f64, tau: f64) -> f64 {
        eta(t, self.last_scan[cell], tau)
    }

    /// `eta_c(t)` of every cell, in cell order.
    pub fn etas(&self, t: f64, tau: f64) -> impl Iterator<Item = f64> + '_ {
        self.last_scan.iter().map(move |&last| eta(t, last, tau))
    }

    pub fn mark(&mut self, cell: usize, t: f64) {
        self.last_scan[cell] = t;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eta_formula() {
        assert_eq!(eta(5.0, NEVER, 10.0), 1.0);
        assert_eq!(eta(5.0, 5.0, 10.0), 0.0);
        let expected = 1.0 - (-0.5f64).exp();
        assert!((eta(7.0, 2.0, 10.0) - expected).abs() < 1e-15);
    }

    #[test]
    fn integrals_match_quadrature() {
        let (t0, t1, last, tau) = (3.0, 11.0, 1.5, 4.0);
        let n = 100_000;
        let h = (t1 - t0) / n as f64;
        let (mut a, mut b) = (0.0, 0.0);
        for k in 0..n {
            let e = eta(t0 + (k as f64 + 0.5) * h, last, tau);
            a += e * h;
            b += e * e * h;
        }
        let (i1, i2) = eta_integrals(t0, t1, last, tau);
        assert!(
            (i1 - a).abs() < 1e-8 && (i2 - b).abs() < 1e-8,
            "{i1} {a} {i2} {b}"
        );
    }

    #[test]
    fn never_scanned_integrates_to_the_span() {
        assert_eq!(eta_integrals(2.0, 5.0, NEVER, 10.0), (3.0, 3.0));
    }

    #[test]
    fn map_mean() {
        let mean = |m: &ScanMap, t: f64| m.etas(t, 1.0).sum::<f64>() / 4.0;
        let mut m = ScanMap::new(4);
        assert_eq!(mean(&m, 0.0), 1.0);
        m.mark(0, 1.0);
        m.mark(1, 1.0);
        assert!((mean(&m, 1.0) - 0.5).abs() < 1e-15);
    }
}
