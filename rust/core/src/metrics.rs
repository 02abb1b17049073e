//! The paper's metrics (SPEC section 5), accumulated exactly: the time average
//! and time variance of each cell's `eta` are integrals of the closed-form
//! `eta(t)` between scans, not sums over sampled steps.
//!
//! Scans happen at sensing instants `i * h` (`h = dt / scan_substeps`), and
//! every cell is integrated at least at each step end, so the gap since a
//! cell was last integrated is 1 to `scan_substeps` instants: the decay over
//! a gap comes from a small table and integrating costs no `exp`.

use serde::{Deserialize, Serialize};

use crate::uncertainty::{eta_integrals_from_decays, NEVER};

/// `gap as f64 * instant`: the length of a gap of `gap` instants. Converted
/// through `i64`, one instruction instead of the unsigned conversion's six:
/// the same value for every gap below 2^63 instants (and gaps are far below
/// 2^53, where the conversion is exact either way).
#[inline]
fn gap_length(gap: u64, instant: f64) -> f64 {
    debug_assert!(gap < 1 << 63);
    gap as i64 as f64 * instant
}

/// Per-cell integrals of `eta` and `eta^2`, plus the other episode counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// `int_0^t eta_c` per cell.
    eta_integral: Vec<f64>,
    /// `int_0^t eta_c^2` per cell.
    eta_sq_integral: Vec<f64>,
    /// Instant up to which each cell has been integrated.
    integrated_until: Vec<u64>,
    /// `exp(-(t - last) / tau)` at that instant (`1 - eta`; 0 for never scanned).
    decay_until: Vec<f64>,
    /// Time between instants, s.
    instant: f64,
    tau: f64,
    /// `exp(-g h / tau)` for gaps `g = 0 ..= scan_substeps` instants.
    gap_decay: Vec<f64>,
    ever_scanned: Vec<bool>,
    pub elapsed: f64,
    pub agent_collisions: u64,
    pub obstacle_collisions: u64,
    /// Time of the first detection of each target, `None` until then.
    pub first_detection: Vec<Option<f64>>,
    /// Distance driven by each agent, m.
    pub distance: Vec<f64>,
    /// Steps in which each agent's action came from the planner.
    pub planner_steps: Vec<u64>,
    pub steps: u64,
    /// One entry per step end.
    pub series: TimeSeries,
}

/// What the counters of a loaded state must agree with.
pub(crate) struct Expected<'a> {
    pub cells: usize,
    pub agents: usize,
    pub targets: usize,
    pub instant: f64,
    pub substeps: usize,
    pub tau: f64,
    pub step: u64,
    pub time: f64,
    /// Upper bound of each agent's distance, m.
    pub max_distance: f64,
    /// Last scan of every cell of the global map.
    pub scanned: &'a [f64],
    /// Last detection of every target.
    pub detected: &'a [f64],
}

/// Values at the end of every step.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeSeries {
    pub time: Vec<f64>,
    /// `mean_c eta_c(t)` of the global map.
    pub mean_uncertainty: Vec<f64>,
    /// `T(t) = sum_k T_k(t)`.
    pub total_target_strength: Vec<f64>,
    /// Share of cells scanned at least once.
    pub coverage: Vec<f64>,
    /// Agent-agent contacts so far.
    pub agent_collisions: Vec<f64>,
}

impl Metrics {
    /// Counters for an episode whose sensing instants are `instant` seconds
    /// apart, `substeps` per step.
    pub fn new(
        cells: usize,
        agents: usize,
        targets: usize,
        instant: f64,
        substeps: usize,
        tau: f64,
    ) -> Self {
        Metrics {
            eta_integral: vec![0.0; cells],
            eta_sq_integral: vec![0.0; cells],
            integrated_until: vec![0; cells],
            decay_until: vec![0.0; cells],
            instant,
            tau,
            gap_decay: (0..=substeps)
                .map(|g| (-(g as f64) * instant / tau).exp())
                .collect(),
            ever_scanned: vec![false; cells],
            elapsed: 0.0,
            agent_collisions: 0,
            obstacle_collisions: 0,
            first_detection: vec![None; targets],
            distance: vec![0.0; agents],
            planner_steps: vec![0; agents],
            steps: 0,
            series: TimeSeries::default(),
        }
    }

    /// Integrates cell `cell` up to sensing instant `until` and returns
    /// `exp(-(t - last) / tau)` there, i.e. `1 - eta_c(t)`.
    #[inline]
    pub fn integrate_cell(&mut self, cell: usize, until: u64) -> f64 {
        let from = self.integrated_until[cell];
        if until <= from {
            return self.decay_until[cell];
        }
        let gap = (until - from) as usize;
        let factor = match self.gap_decay.get(gap) {
            Some(&f) => f,
            None => (-(gap as f64) * self.instant / self.tau).exp(),
        };
        let (e0, e1) = (self.decay_until[cell], self.decay_until[cell] * factor);
        let span = gap_length(gap as u64, self.instant);
        let (a, b) = eta_integrals_from_decays(span, e0, e1, self.tau);
        self.eta_integral[cell] += a;
        self.eta_sq_integral[cell] += b;
        self.integrated_until[cell] = until;
        self.decay_until[cell] = e1;
        e1
    }

    /// Integrates every cell up to sensing instant `until` (at or after each
    /// cell's last integration, at most the table's gap before it, as at a step
    /// end) and returns `sum_c eta_c` there, in cell order. The same arithmetic
    /// as [`Metrics::integrate_cell`], in one pass over the arrays.
    pub fn integrate_all(&mut self, until: u64) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            if let Some(eta_sum) = unsafe { avx2::integrate_all(self, until) } {
                return eta_sum;
            }
        }
        let (instant, tau) = (self.instant, self.tau);
        let mut eta_sum = 0.0;
        let cells = self
            .eta_integral
            .iter_mut()
            .zip(self.eta_sq_integral.iter_mut())
            .zip(self.integrated_until.iter_mut())
            .zip(self.decay_until.iter_mut());
        for (((i1, i2), from), decay) in cells {
            if until > *from {
                let gap = (until - *from) as usize;
                let factor = match self.gap_decay.get(gap) {
                    Some(&f) => f,
                    None => (-(gap as f64) * instant / tau).exp(),
                };
                let (e0, e1) = (*decay, *decay * factor);
                let span = gap_length(gap as u64, instant);
                let (a, b) = eta_integrals_from_decays(span, e0, e1, tau);
                *i1 += a;
                *i2 += b;
                *from = until;
                *decay = e1;
            }
            eta_sum += 1.0 - *decay;
        }
        eta_sum
    }

    /// The bookkeeping of the scans at sensing instant `until` (time `t`),
    /// given as runs of cells `(agent, start, end)` in scan order (agent by
    /// agent, each agent's cells in cell order), with the global last-scan
    /// times `last`, the number of agents scanning each cell at this instant
    /// `scanners` and each cell's share of its `eta`, `shares` (all indexed by
    /// cell). In scan order: a cell not yet scanned at `t` is integrated to
    /// `until` and marked scanned, at `t` in `last` too, and its share set to
    /// its `eta` just before the scan over `scanners * total`; each scanned
    /// cell's share (set now or by an earlier scanner at this instant) is
    /// added to its agent's `removed`. `scanners` is left all zero. The same
    /// arithmetic as [`Metrics::integrate_cell`] and [`Metrics::mark_scanned`]
    /// cell by cell, without an index check per cell.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn scan_runs(
        &mut self,
        runs: &[(usize, usize, usize)],
        until: u64,
        t: f64,
        total: f64,
        last: &mut [f64],
        scanners: &mut [u32],
        shares: &mut [f64],
        removed: &mut [f64],
    ) {
        let (instant, tau) = (self.instant, self.tau);
        let n = self.eta_integral.len();
        let (i1, i2) = (&mut self.eta_integral[..n], &mut self.eta_sq_integral[..n]);
        let (from, decay) = (&mut self.integrated_until[..n], &mut self.decay_until[..n]);
        let ever = &mut self.ever_scanned[..n];
        let (last, scanners, shares) = (&mut last[..n], &mut scanners[..n], &mut shares[..n]);
        for &(agent, start, end) in runs {
            assert!(start <= end && end <= n, "a scan run outside the grid");
            let mut sum = removed[agent];
            for c in start..end {
                let scanned_by = std::mem::take(&mut scanners[c]);
                if last[c] < t {
                    let mut e1 = decay[c];
                    if until > from[c] {
                        let gap = until - from[c];
                        let factor = match self.gap_decay.get(gap as usize) {
                            Some(&f) => f,
                            None => (-(gap as f64) * instant / tau).exp(),
                        };
                        let e0 = decay[c];
                        e1 = e0 * factor;
                        let span = gap_length(gap, instant);
                        let (a, b) = eta_integrals_from_decays(span, e0, e1, tau);
                        i1[c] += a;
                        i2[c] += b;
                        from[c] = until;
                    }
                    shares[c] = (1.0 - e1) / (scanned_by as f64 * total);
                    ever[c] = true;
                    decay[c] = 1.0;
                    last[c] = t;
                }
                sum += shares[c];
            }
            removed[agent] = sum;
        }
    }

    /// Records a scan of `cell` at the time it was last integrated to.
    pub fn mark_scanned(&mut self, cell: usize) {
        self.ever_scanned[cell] = true;
        self.decay_until[cell] = 1.0;
    }

    /// Whether the per-cell, per-agent and per-target vectors have these sizes.
    pub fn is_consistent(&self, cells: usize, agents: usize, targets: usize) -> bool {
        [&self.eta_integral, &self.eta_sq_integral, &self.decay_until]
            .iter()
            .all(|v| v.len() == cells)
            && self.integrated_until.len() == cells
            && self.ever_scanned.len() == cells
            && self.distance.len() == agents
            && self.planner_steps.len() == agents
            && self.first_detection.len() == targets
    }

    /// Every invariant of the counters of a stepped episode (for loaded
    /// states): sizes, the derived constants, integrals within `[0, time]`,
    /// detection times consistent with the simulator's, series of one entry
    /// per step within their ranges.
    pub(crate) fn check(&self, e: &Expected<'_>) -> Result<(), String> {
        if !self.is_consistent(e.cells, e.agents, e.targets) {
            return Err("sizes do not match the config".into());
        }
        let fresh = Metrics::new(0, 0, 0, e.instant, e.substeps, e.tau);
        if self.instant != fresh.instant
            || self.tau != fresh.tau
            || self.gap_decay != fresh.gap_decay
        {
            return Err("the time step or tau does not match the config".into());
        }
        let until = e.step * e.substeps as u64;
        if self.integrated_until.iter().any(|&i| i != until) {
            return Err(format!("cells not integrated to instant {until}"));
        }
        if self.steps != e.step || self.elapsed != e.time {
            return Err(format!(
                "{} steps / {} s recorded, the state is at step {} ({} s)",
                self.steps, self.elapsed, e.step, e.time
            ));
        }
        // Sums of rounded pieces may overshoot by a hair.
        let slack = 1e-6 * (1.0 + e.time);
        let integral_ok = |v: &f64| v.is_finite() && *v >= -slack && *v <= e.time + slack;
        if !(self.eta_integral.iter().all(integral_ok)
            && self.eta_sq_integral.iter().all(integral_ok)
            && self.decay_until.iter().all(|d| (0.0..=1.0).contains(d)))
        {
            return Err("a cell integral outside [0, time] or a decay outside [0, 1]".into());
        }
        let scanned_ok = self
            .ever_scanned
            .iter()
            .zip(e.scanned)
            .all(|(&s, &last)| s == (last != NEVER));
        if !scanned_ok {
            return Err("the scanned cells do not match the global map".into());
        }
        let detections_ok = self
            .first_detection
            .iter()
            .zip(e.detected)
            .all(|(first, &last)| match first {
                None => last == NEVER,
                Some(t) => *t >= 0.0 && *t <= last && last != NEVER,
            });
        if !detections_ok {
            return Err("first detection times do not match the detections".into());
        }
        let most = e.max_distance * (1.0 + 1e-6);
        let agents_ok = self
            .distance
            .iter()
            .all(|d| d.is_finite() && *d >= 0.0 && *d <= most)
            && self.planner_steps.iter().all(|&s| s <= e.step);
        let n = e.agents as u64;
        let collisions_ok = self.obstacle_collisions <= e.step * n
            && self.agent_collisions <= e.step * e.substeps as u64 * n * n;
        if !(agents_ok && collisions_ok) {
            return Err(
                "distances, planner steps or collision counts beyond what the steps allow".into(),
            );
        }
        let s = &self.series;
        let lengths = [
            s.time.len(),
            s.mean_uncertainty.len(),
            s.total_target_strength.len(),
            s.coverage.len(),
            s.agent_collisions.len(),
        ];
        if lengths.iter().any(|&l| l as u64 != e.step) {
            return Err(format!(
                "series of lengths {lengths:?}, not one entry per step"
            ));
        }
        let within = |v: &[f64], high: f64| v.iter().all(|x| (0.0..=high + 1e-9).contains(x));
        let rising = |v: &[f64]| v.windows(2).all(|w| w[0] <= w[1]);
        let series_ok = within(&s.time, e.time)
            && rising(&s.time)
            && within(&s.mean_uncertainty, 1.0)
            && within(&s.total_target_strength, e.targets as f64)
            && within(&s.coverage, 1.0)
            && within(&s.agent_collisions, self.agent_collisions as f64)
            && rising(&s.agent_collisions);
        if !series_ok {
            return Err("a series value outside its range".into());
        }
        Ok(())
    }

    pub fn coverage(&self) -> f64 {
        self.ever_scanned.iter().filter(|&&s| s).count() as f64 / self.ever_scanned.len() as f64
    }

    /// Per-cell time averages `M[eta_c]` (needs every cell integrated to `elapsed`).
    pub fn cell_means(&self) -> Vec<f64> {
        if self.elapsed <= 0.0 {
            return vec![1.0; self.eta_integral.len()];
        }
        self.eta_integral.iter().map(|i| i / self.elapsed).collect()
    }

    /// Per-cell time variances `Var[eta_c] = M[eta_c^2] - M[eta_c]^2`.
    pub fn cell_variances(&self) -> Vec<f64> {
        if self.elapsed <= 0.0 {
            return vec![0.0; self.eta_integral.len()];
        }
        self.eta_integral
            .iter()
            .zip(&self.eta_sq_integral)
            .map(|(i1, i2)| {
                let m = i1 / self.elapsed;
                (i2 / self.elapsed - m * m).max(0.0)
            })
            .collect()
    }

    /// The episode summary so far, as `(name, value)` pairs.
    pub fn summary(&self) -> Vec<(&'static str, f64)> {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let detected: Vec<f64> = self.first_detection.iter().flatten().copied().collect();
        let all_detected = detected.len() == self.first_detection.len();
        let last = |v: &Vec<f64>| v.last().copied().unwrap_or(f64::NAN);
        let planner_share = if self.steps == 0 {
            0.0
        } else {
            self.planner_steps.iter().sum::<u64>() as f64
                / (self.steps as f64 * self.planner_steps.len() as f64)
        };
        vec![
            ("steps", self.steps as f64),
            ("time", self.elapsed),
            ("mean_uncertainty", mean(&self.cell_means())),
            ("uncertainty_variance", mean(&self.cell_variances())),
            (
                "final_mean_uncertainty",
                last(&self.series.mean_uncertainty),
            ),
            (
                "mean_total_target_strength",
                mean(&self.series.total_target_strength),
            ),
            (
                "final_total_target_strength",
                last(&self.series.total_target_strength),
            ),
            ("coverage", self.coverage()),
            ("agent_collisions", self.agent_collisions as f64),
            ("obstacle_collisions", self.obstacle_collisions as f64),
            ("targets_detected", detected.len() as f64),
            (
                "mean_time_to_first_detection",
                if detected.is_empty() {
                    f64::NAN
                } else {
                    mean(&detected)
                },
            ),
            (
                "time_to_all_detected",
                if all_detected {
                    detected.iter().copied().fold(0.0, f64::max)
                } else {
                    f64::NAN
                },
            ),
            ("mean_distance_travelled", mean(&self.distance)),
            ("planner_share", planner_share),
        ]
    }
}

/// [`Metrics::integrate_all`] four cells at a time: the same float64
/// operations in the same order on vectors (a gap of 0 leaving the cell as
/// it is by a blend instead of a branch), the etas added up one by one in
/// cell order.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{gap_length, Metrics};
    use crate::config::MAX_SUBSTEPS;
    use std::arch::x86_64::*;

    /// `None`, changing nothing, unless every cell's gap to `until` is within
    /// the decay table (`0 ..= scan_substeps` instants, as at a step end).
    #[target_feature(enable = "avx,avx2")]
    pub(super) fn integrate_all(m: &mut Metrics, until: u64) -> Option<f64> {
        let top = m.gap_decay.len() - 1;
        let n = m.eta_integral.len();
        let from = &m.integrated_until[..n];
        let (whole, vtop, zero) = (
            n - n % 4,
            _mm256_set1_epi64x(top as i64),
            _mm256_setzero_si256(),
        );
        let vuntil = _mm256_set1_epi64x(until as i64);
        let mut outside = zero;
        for c in (0..whole).step_by(4) {
            // SAFETY: c + 4 <= n = from.len()
            let f = unsafe { _mm256_loadu_si256(from.as_ptr().add(c).cast()) };
            // a gap in 0 ..= top as u64 is exactly one in 0 ..= top as i64
            let gap = _mm256_sub_epi64(vuntil, f);
            let bad = _mm256_or_si256(_mm256_cmpgt_epi64(gap, vtop), _mm256_cmpgt_epi64(zero, gap));
            outside = _mm256_or_si256(outside, bad);
        }
        let tail_ok = from[whole..]
            .iter()
            .all(|&f| f <= until && until - f <= top as u64);
        if _mm256_testz_si256(outside, outside) == 0 || top > MAX_SUBSTEPS || !tail_ok {
            return None;
        }
        // gap_length of every gap of the table, as the lanes read it
        let mut spans = [0.0; MAX_SUBSTEPS + 1];
        for (g, span) in spans.iter_mut().enumerate().take(top + 1) {
            *span = gap_length(g as u64, m.instant);
        }
        let tau = m.tau;
        let (vtau, vtwo_tau, vhalf_tau) = (
            _mm256_set1_pd(tau),
            _mm256_set1_pd(2.0 * tau),
            _mm256_set1_pd(0.5 * tau),
        );
        let ones = _mm256_set1_pd(1.0);
        let (decays, spans) = (m.gap_decay.as_ptr(), spans.as_ptr());
        let (i1, i2) = (&mut m.eta_integral[..n], &mut m.eta_sq_integral[..n]);
        let (from, decay) = (&mut m.integrated_until[..n], &mut m.decay_until[..n]);
        let mut eta_sum = 0.0;
        for c in (0..whole).step_by(4) {
            // SAFETY: c + 4 <= n, within every array; every gap indexes both
            // tables (checked above).
            unsafe {
                let gap = _mm256_sub_epi64(vuntil, _mm256_loadu_si256(from.as_ptr().add(c).cast()));
                let factor = _mm256_i64gather_pd::<8>(decays, gap);
                let span = _mm256_i64gather_pd::<8>(spans, gap);
                let e0 = _mm256_loadu_pd(decay.as_ptr().add(c));
                let e1 = _mm256_mul_pd(e0, factor);
                let drop = _mm256_sub_pd(e0, e1);
                let a = _mm256_sub_pd(span, _mm256_mul_pd(vtau, drop));
                let squares = _mm256_sub_pd(_mm256_mul_pd(e0, e0), _mm256_mul_pd(e1, e1));
                let b = _mm256_add_pd(
                    _mm256_sub_pd(span, _mm256_mul_pd(vtwo_tau, drop)),
                    _mm256_mul_pd(vhalf_tau, squares),
                );
                // all ones where the gap is 0: the old values stay there
                let stay = _mm256_castsi256_pd(_mm256_cmpeq_epi64(gap, zero));
                let p1 = i1.as_mut_ptr().add(c);
                let old1 = _mm256_loadu_pd(p1);
                _mm256_storeu_pd(p1, _mm256_blendv_pd(_mm256_add_pd(old1, a), old1, stay));
                let p2 = i2.as_mut_ptr().add(c);
                let old2 = _mm256_loadu_pd(p2);
                _mm256_storeu_pd(p2, _mm256_blendv_pd(_mm256_add_pd(old2, b), old2, stay));
                let now = _mm256_blendv_pd(e1, e0, stay);
                _mm256_storeu_pd(decay.as_mut_ptr().add(c), now);
                _mm256_storeu_si256(from.as_mut_ptr().add(c).cast(), vuntil);
                let mut etas = [0.0; 4];
                _mm256_storeu_pd(etas.as_mut_ptr(), _mm256_sub_pd(ones, now));
                for eta in etas {
                    eta_sum += eta;
                }
            }
        }
        for c in whole..n {
            eta_sum += 1.0 - m.integrate_cell(c, until);
        }
        Some(eta_sum)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_built_trajectory_of_one_cell() {
        // One cell, tau = 1, instants 0.5 s apart (2 per step): never scanned on
        // [0, 1] (eta = 1), scanned at t = 1, then eta = 1 - exp(-(t - 1)) on [1, 3].
        let mut m = Metrics::new(1, 1, 0, 0.5, 2, 1.0);
        m.integrate_cell(0, 2);
        m.mark_scanned(0);
        m.integrate_cell(0, 4);
        m.integrate_cell(0, 6);
        m.elapsed = 3.0;
        let e2 = (-2.0f64).exp();
        let int1 = 1.0 + (2.0 - (1.0 - e2));
        let int2 = 1.0 + (2.0 - 2.0 * (1.0 - e2) + 0.5 * (1.0 - e2 * e2));
        let mean = int1 / 3.0;
        assert!((m.cell_means()[0] - mean).abs() < 1e-14);
        assert!((m.cell_variances()[0] - (int2 / 3.0 - mean * mean)).abs() < 1e-14);
    }

    #[test]
    fn scan_runs_match_the_cell_by_cell_bookkeeping() {
        // 3 agents scanning overlapping runs of a 12-cell grid at instants
        // 1..40 (4 a step), with step ends integrating every cell, long gaps
        // (past the decay table) and cells never scanned: every integral,
        // decay, share and reward bit for bit as the cell-by-cell path.
        let (cells, instant, substeps, tau) = (12, 0.125, 4, 3.0);
        let mut fast = Metrics::new(cells, 3, 0, instant, substeps, tau);
        let mut slow = fast.clone();
        let (mut last_f, mut last_s) = (vec![NEVER; cells], vec![NEVER; cells]);
        let (mut scanners, mut shares_f, mut shares_s) =
            (vec![0u32; cells], vec![0.0; cells], vec![0.0; cells]);
        let (mut removed_f, mut removed_s) = (vec![0.0; 3], vec![0.0; 3]);
        let mut draws = crate::rng::XorShift::new(0x9E37_79B9_7F4A_7C15);
        let mut next = |n: usize| (draws.next_u64() % n as u64) as usize;
        for until in (1..40u64).chain([57, 58, 90]) {
            let t = until as f64 * instant;
            let mut runs = Vec::new();
            for agent in 0..3 {
                for _ in 0..next(3) {
                    let start = next(cells);
                    runs.push((agent, start, (start + next(5)).min(cells)));
                }
            }
            for &(_, a, b) in &runs {
                (a..b).for_each(|c| scanners[c] += 1);
            }
            // the cell-by-cell reference (the scan before runs)
            for &(agent, a, b) in &runs {
                for c in a..b {
                    if last_s[c] < t {
                        let eta = 1.0 - slow.integrate_cell(c, until);
                        shares_s[c] = eta / (scanners[c] as f64 * cells as f64);
                        slow.mark_scanned(c);
                        last_s[c] = t;
                    }
                    removed_s[agent] += shares_s[c];
                }
            }
            fast.scan_runs(
                &runs,
                until,
                t,
                cells as f64,
                &mut last_f,
                &mut scanners,
                &mut shares_f,
                &mut removed_f,
            );
            assert!(scanners.iter().all(|&n| n == 0));
            assert_eq!(fast, slow, "instant {until}");
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&last_f), bits(&last_s));
            assert_eq!(bits(&shares_f), bits(&shares_s));
            assert_eq!(bits(&removed_f), bits(&removed_s));
            if until % substeps as u64 == 0 && until < 40 {
                let (a, b) = (fast.integrate_all(until), slow.integrate_all(until));
                assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }

    #[test]
    fn integrating_returns_one_minus_eta() {
        let mut m = Metrics::new(1, 1, 0, 0.25, 4, 3.0);
        m.integrate_cell(0, 1);
        m.mark_scanned(0);
        let decay = m.integrate_cell(0, 4);
        assert!((decay - (-0.75f64 / 3.0).exp()).abs() < 1e-15);
        // Gaps longer than the table fall back to exp.
        let later = m.integrate_cell(0, 20);
        assert!((later - (-4.75f64 / 3.0).exp()).abs() < 1e-14);
    }

    #[test]
    fn integrating_all_cells_matches_one_by_one() {
        let mut one = Metrics::new(3, 1, 0, 0.25, 4, 3.0);
        one.integrate_cell(1, 2);
        one.mark_scanned(1);
        one.integrate_cell(2, 3);
        one.mark_scanned(2);
        let mut all = one.clone();
        let mut sum = 0.0;
        for c in 0..3 {
            sum += 1.0 - one.integrate_cell(c, 4);
        }
        assert_eq!(all.integrate_all(4), sum);
        assert_eq!(all, one);
        // Past the table: exp, as one by one.
        for c in 0..3 {
            one.integrate_cell(c, 30);
        }
        all.integrate_all(30);
        assert_eq!(all, one);
    }

    #[test]
    fn integrating_all_cells_at_step_ends_matches_one_by_one() {
        // 23 cells (whole vectors and a tail) scanned at scattered instants,
        // every gap 0 to 4 at the step ends, some cells never scanned: the
        // sums and every integral bit for bit as cell by cell.
        let (cells, substeps) = (23, 4u64);
        let mut all = Metrics::new(cells, 1, 0, 0.125, substeps as usize, 7.0);
        let mut one = all.clone();
        for step in 1..60u64 {
            for s in 1..=substeps {
                let until = (step - 1) * substeps + s;
                for c in (0..cells).filter(|&c| (c as u64 * 7 + until * 3) % 11 < 2 && c % 5 != 0) {
                    for m in [&mut all, &mut one] {
                        m.integrate_cell(c, until);
                        m.mark_scanned(c);
                    }
                }
            }
            let until = step * substeps;
            let mut sum = 0.0;
            for c in 0..cells {
                sum += 1.0 - one.integrate_cell(c, until);
            }
            assert_eq!(
                all.integrate_all(until).to_bits(),
                sum.to_bits(),
                "step {step}"
            );
            assert_eq!(all, one, "step {step}");
        }
        // a gap past the table: the cell-by-cell path, as one by one
        let mut sum = 0.0;
        for c in 0..cells {
            sum += 1.0 - one.integrate_cell(c, 300);
        }
        assert_eq!(all.integrate_all(300).to_bits(), sum.to_bits());
        assert_eq!(all, one);
    }

    #[test]
    fn constant_eta_has_zero_variance() {
        let mut m = Metrics::new(2, 1, 0, 1.0, 4, 1.0);
        m.integrate_cell(0, 4);
        m.integrate_cell(1, 4);
        m.elapsed = 4.0;
        assert_eq!(m.cell_means(), vec![1.0, 1.0]);
        assert_eq!(m.cell_variances(), vec![0.0, 0.0]);
    }

    #[test]
    fn summary_counts_detections() {
        let mut m = Metrics::new(1, 2, 2, 0.125, 4, 10.0);
        m.first_detection[1] = Some(2.5);
        let s: std::collections::HashMap<_, _> = m.summary().into_iter().collect();
        assert_eq!(s["targets_detected"], 1.0);
        assert_eq!(s["mean_time_to_first_detection"], 2.5);
        assert!(s["time_to_all_detected"].is_nan());
    }
}
