//! Cell uncertainty and target strength (SPEC section 4, the paper's eqs.):
//! `eta(t) = 1 - exp(-(t - t') / tau)`, `t'` the last scan; never scanned is 1.
//! A last-scan time of `-inf` stands for "never", which makes the same
//! formulas give 1 without a special case.

use std::sync::Arc;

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

/// Longest table of [`EtaTable`]; longer memories fall back to `exp`.
const MAX_TABLE: usize = 1 << 16;

impl Default for EtaTable {
    /// No entries (a placeholder before the config is known).
    fn default() -> Self {
        EtaTable {
            etas: Arc::from(Vec::new()),
            inv_instant: 0.0,
            tau: 0.0,
            saturates: false,
        }
    }
}

/// `eta` after a whole number of sensing instants, from a table instead of
/// `exp`. Scans and step ends fall on instants `i * h`, so `t - last` is a
/// whole number `g` of instants for every stored time, and `eta` is
/// `1 - exp(-g h / tau)` up to rounding; past the table's end it is 1
/// exactly (the decay is below half an ulp of 1). Times off the instant grid
/// (a hand-built state) take the exact formula.
///
/// The entries are shared (an `Arc`): every clone of a simulator, such as the
/// sub-environments of a vector env, reads one copy.
#[derive(Debug, Clone, PartialEq)]
pub struct EtaTable {
    /// `1 - exp(-g h / tau)`, `g = 0 ..`.
    etas: Arc<[f64]>,
    inv_instant: f64,
    tau: f64,
    /// Whether gaps past the table give 1 exactly.
    saturates: bool,
}

impl EtaTable {
    pub fn new(instant: f64, tau: f64) -> Self {
        let mut etas = Vec::new();
        let mut saturates = false;
        while etas.len() < MAX_TABLE {
            let decay = (-(etas.len() as f64) * instant / tau).exp();
            if 1.0 - decay == 1.0 {
                saturates = true;
                break;
            }
            etas.push(1.0 - decay);
        }
        EtaTable {
            etas: etas.into(),
            inv_instant: 1.0 / instant,
            tau,
            saturates,
        }
    }

    /// The tables of `tau` and `tau_target`, one set of entries when the two are equal.
    pub fn pair(instant: f64, tau: f64, tau_target: f64) -> (Self, Self) {
        let cells = EtaTable::new(instant, tau);
        let targets = if tau_target.to_bits() == tau.to_bits() {
            cells.clone()
        } else {
            EtaTable::new(instant, tau_target)
        };
        (cells, targets)
    }

    /// Whether `self` and `other` read the same entries in memory.
    pub fn shares_entries_with(&self, other: &EtaTable) -> bool {
        Arc::ptr_eq(&self.etas, &other.etas)
    }

    /// Heap bytes of the entries (with the `Arc`'s two counts).
    pub fn heap_bytes(&self) -> usize {
        2 * std::mem::size_of::<usize>() + std::mem::size_of_val(&*self.etas)
    }

    /// How many tables read these entries (this one included).
    pub fn holders(&self) -> usize {
        Arc::strong_count(&self.etas)
    }

    /// No entries (a placeholder before the config is known).
    pub fn is_empty(&self) -> bool {
        self.etas.is_empty()
    }

    /// `eta(t, last, tau)` for a `last` and `t` on the instant grid.
    #[inline]
    pub fn eta(&self, t: f64, last: f64) -> f64 {
        if last == NEVER {
            return 1.0;
        }
        let gap = (t - last) * self.inv_instant;
        // Rounded by truncation (`round` is a library call without SSE4.1),
        // to a `u32` (a shorter conversion than to `usize`): a gap of 2^32
        // instants or more fails the check and takes the formula, which past
        // the table's end gives what the table would (1 where it saturates).
        let g = (gap + 0.5) as u32;
        if gap > -0.5 && (gap - g as f64).abs() <= 1e-6 {
            match self.etas.get(g as usize) {
                Some(&e) => return e,
                None if self.saturates => return 1.0,
                None => {}
            }
        }
        eta(t, last, self.tau)
    }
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
    fn table_matches_the_formula() {
        let (h, tau) = (0.125, 10.0);
        let table = EtaTable::new(h, tau);
        assert_eq!(table.eta(3.0, NEVER), 1.0);
        assert_eq!(table.eta(3.0, 3.0), 0.0);
        for g in [1u64, 7, 80, 2000, 2990, 3100, 100_000] {
            let (last, t) = (0.5, 0.5 + g as f64 * h);
            let (a, b) = (table.eta(t, last), eta(t, last, tau));
            assert!((a - b).abs() <= 4.0 * f64::EPSILON, "{g}: {a} {b}");
        }
        assert_eq!(table.eta(0.5 + 1e5 * h, 0.5), 1.0);
        // Gaps about 2^32 instants and past 2^32 (beyond the u32 rounding): still 1.
        for g in [(1u64 << 32) - 1, 1 << 32, (1 << 32) + 1, 1 << 40, 1 << 60] {
            assert_eq!(table.eta(g as f64 * h, 0.0), 1.0, "{g}");
        }
        // Off the instant grid: the exact formula.
        assert_eq!(table.eta(1.3, 0.2), eta(1.3, 0.2, tau));
        // A memory too long to tabulate falls back to exp past the table.
        let long = EtaTable::new(1e-3, 1e3);
        let t = (MAX_TABLE + 10) as f64 * 1e-3;
        assert!((long.eta(t, 0.0) - eta(t, 0.0, 1e3)).abs() < 1e-12);
        for g in [(1u64 << 32) - 1, 1 << 32, 1 << 40] {
            let t = g as f64 * 1e-3;
            assert_eq!(long.eta(t, 0.0), eta(t, 0.0, 1e3), "{g}");
        }
    }

    #[test]
    fn equal_memories_and_clones_share_one_table() {
        let (cells, targets) = EtaTable::pair(0.125, 10.0, 10.0);
        assert!(cells.shares_entries_with(&targets));
        assert!(cells.clone().shares_entries_with(&cells));
        let (cells, targets) = EtaTable::pair(0.125, 10.0, 20.0);
        assert!(!cells.shares_entries_with(&targets));
        assert_eq!(targets, EtaTable::new(0.125, 20.0));
        // a fresh table of the same settings reads equal, from its own entries
        let fresh = EtaTable::new(0.125, 10.0);
        assert!(fresh == cells && !fresh.shares_entries_with(&cells));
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
