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

impl EtaTable {
    /// `eta(t, last) as f32` of every `last` of `lasts` into `out` (of the same
    /// length): the bits of [`EtaTable::eta`] cell by cell, four cells at a
    /// time in AVX2 where the CPU has it (the observations' maps).
    pub fn etas_f32_into(&self, t: f64, lasts: &[f64], out: &mut [f32]) {
        assert_eq!(lasts.len(), out.len(), "one output per last-scan time");
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX and AVX2, checked just above.
            unsafe { avx2::etas_f32_into(self, t, lasts, out) };
            return;
        }
        for (o, &last) in out.iter_mut().zip(lasts) {
            *o = self.eta(t, last) as f32;
        }
    }
}

/// [`EtaTable::etas_f32_into`] four cells to a vector, eight at a time: the
/// gap and its check are [`EtaTable::eta`]'s float64 operations on vectors,
/// the entry gathered from the table; eight cells of which any would not be
/// read from the table (nor be "never") go through `eta` one by one, as the
/// last `len % 8`.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{EtaTable, NEVER};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx,avx2")]
    pub(super) fn etas_f32_into(table: &EtaTable, t: f64, lasts: &[f64], out: &mut [f32]) {
        let entries = &table.etas;
        let (vt, vinv, half) = (
            _mm256_set1_pd(t),
            _mm256_set1_pd(table.inv_instant),
            _mm256_set1_pd(0.5),
        );
        let (ones, never, tolerance) = (
            _mm256_set1_pd(1.0),
            _mm256_set1_pd(NEVER),
            _mm256_set1_pd(1e-6),
        );
        // the table's length, at most 2^16: exactly an f64 and an i32
        let top = _mm256_set1_pd(entries.len() as f64);
        let magnitude = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
        // Lanes that `eta` reads from the table, with their entries' indices.
        // `(gap + 0.5) as u32` is the truncation `g` where `gap + 0.5` lies in
        // 0 .. len; `|gap - g| <= 1e-6` fails wherever it lies in -2^31 .. 0
        // (there `g - gap` is at least 0.5) and where the conversion fails
        // (`g = -2^31`, or NaN), and implies `gap > -0.5`; so the lanes are
        // those below `top` within the tolerance, every index in 0 .. len.
        let lookup = |last: __m256d| {
            let gap = _mm256_mul_pd(_mm256_sub_pd(vt, last), vinv);
            let rounded = _mm256_add_pd(gap, half);
            let g = _mm256_cvttpd_epi32(rounded);
            let off = _mm256_and_pd(_mm256_sub_pd(gap, _mm256_cvtepi32_pd(g)), magnitude);
            let entry = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_LT_OQ>(rounded, top),
                _mm256_cmp_pd::<_CMP_LE_OQ>(off, tolerance),
            );
            let known = _mm256_or_pd(entry, _mm256_cmp_pd::<_CMP_EQ_OQ>(last, never));
            (g, entry, known)
        };
        let mut cells = lasts.chunks_exact(8).zip(out.chunks_exact_mut(8));
        for (last8, out8) in &mut cells {
            // SAFETY: 8 values in each chunk; a gathered lane's index is below
            // the table's length, the other lanes are masked off (and keep 1,
            // the `eta` of never scanned).
            unsafe {
                let (a, b) = (
                    _mm256_loadu_pd(last8.as_ptr()),
                    _mm256_loadu_pd(last8.as_ptr().add(4)),
                );
                let ((ga, entry_a, known_a), (gb, entry_b, known_b)) = (lookup(a), lookup(b));
                if _mm256_movemask_pd(_mm256_and_pd(known_a, known_b)) != 0b1111 {
                    for (o, &last) in out8.iter_mut().zip(last8) {
                        *o = table.eta(t, last) as f32;
                    }
                    continue;
                }
                let eta_a = _mm256_mask_i32gather_pd::<8>(ones, entries.as_ptr(), ga, entry_a);
                let eta_b = _mm256_mask_i32gather_pd::<8>(ones, entries.as_ptr(), gb, entry_b);
                _mm_storeu_ps(out8.as_mut_ptr(), _mm256_cvtpd_ps(eta_a));
                _mm_storeu_ps(out8.as_mut_ptr().add(4), _mm256_cvtpd_ps(eta_b));
            }
        }
        let done = lasts.len() - lasts.len() % 8;
        for (o, &last) in out[done..].iter_mut().zip(&lasts[done..]) {
            *o = table.eta(t, last) as f32;
        }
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
    fn etas_in_bulk_are_each_cells_eta() {
        // On the instant grid, never scanned, off the grid, NaN, zeros of
        // either sign, times after `t`, gaps past a saturating table and past
        // one that falls back to `exp`; every length of the tail.
        let mut draws = crate::rng::XorShift::new(0x2545_F491_4F6C_DD1D);
        let mut next = || draws.next_u64();
        for (h, tau) in [(0.125, 10.0), (1e-3, 1e3), (0.5, 0.01)] {
            let table = EtaTable::new(h, tau);
            let t = 3000.0 * h;
            let mut lasts = Vec::new();
            for k in 0..4000 {
                lasts.push(match next() % 9 {
                    0 => NEVER,
                    1 => t - (next() % 70_000) as f64 * h,
                    2 => f64::from_bits(next()),
                    3 => t - (next() % 40) as f64 * h + 1e-9,
                    // fixed edges: zeros, now, NaN, infinities, half an instant
                    // (the rounding's tie), a hair off the grid, far past it
                    4 => [
                        0.0,
                        -0.0,
                        t,
                        f64::NAN,
                        f64::INFINITY,
                        -1e300,
                        t - 0.5 * h,
                        t + 0.3 * h,
                        t - 1e-9,
                        t - 1e5 * h,
                    ][k % 10],
                    5 => t + (next() % 8) as f64 * h,
                    _ => t - (next() % 3200) as f64 * h,
                });
            }
            for len in [0, 1, 2, 3, 4, 5, 7, 8, 200, lasts.len()] {
                for start in [0, 1, 3] {
                    let lasts = &lasts[start.min(lasts.len() - len)..][..len];
                    let mut got = vec![f32::NAN; len];
                    table.etas_f32_into(t, lasts, &mut got);
                    for (g, &l) in got.iter().zip(lasts) {
                        let want = table.eta(t, l) as f32;
                        assert_eq!(g.to_bits(), want.to_bits(), "last {l:e}: {g} {want}");
                    }
                }
            }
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
