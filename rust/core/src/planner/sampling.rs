//! Configuration sampling for the RRT (SPEC section 8, step 3): importance
//! sampling from the agent's own map `U_i` (a cell drawn with probability
//! proportional to its uncertainty, then a uniform point in it and a uniform
//! heading), or uniform over the area.

use rand::Rng;
use std::f64::consts::PI;

use crate::config::PlannerSampling;
use crate::dynamics::{wrap_angle, Pose};
use crate::grid::Grid;

/// A draw in `[low, high)` that never panics (a degenerate or NaN range gives `low`
/// or NaN, which the collision checks then reject).
pub(crate) fn uniform_in<R: Rng + ?Sized>(rng: &mut R, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.random::<f64>()
}

/// Draws configurations for one decision. The cumulative cell weights are
/// built once, when the sampler is made, and each draw is a binary search.
#[derive(Debug, Clone)]
pub struct Sampler {
    grid: Grid,
    width: f64,
    height: f64,
    /// `cumulative[c]`: sum of the weights of cells `0..=c`; empty when uniform.
    cumulative: Vec<f64>,
    /// The last cell with a positive weight (a draw that rounds up to the
    /// total lands here, never on a zero-weight cell).
    last_positive: usize,
}

impl Sampler {
    /// A sampler over `[0, width] x [0, height]` cut by `grid`. With
    /// `Importance`, cell `c` is drawn with probability `weights[c] / sum`;
    /// negative or non-finite weights count as 0, and when no weight is
    /// positive (or the weights do not match the grid) it falls back to uniform.
    pub fn new(
        grid: &Grid,
        width: f64,
        height: f64,
        weights: &[f64],
        mode: PlannerSampling,
    ) -> Sampler {
        Sampler::new_in(grid, width, height, weights, mode, Vec::new())
    }

    /// [`Sampler::new`] with its cumulative weights written into `buffer`
    /// (whatever it held is dropped; its room is kept), so that a caller
    /// drawing many samplers can reuse one allocation: see
    /// [`Sampler::into_buffer`].
    pub fn new_in(
        grid: &Grid,
        width: f64,
        height: f64,
        weights: &[f64],
        mode: PlannerSampling,
        mut buffer: Vec<f64>,
    ) -> Sampler {
        buffer.clear();
        let mut sampler = Sampler {
            grid: *grid,
            width,
            height,
            cumulative: buffer,
            last_positive: 0,
        };
        if mode == PlannerSampling::Uniform || weights.len() != grid.len() {
            return sampler;
        }
        let (mut total, mut last_positive) = (0.0, 0);
        sampler
            .cumulative
            .extend(weights.iter().enumerate().map(|(c, &w)| {
                // Adding 0.0 leaves the (never negative zero) total as it
                // is, so skipped weights need no branch.
                let counted = w > 0.0 && w < f64::INFINITY;
                total += if counted { w } else { 0.0 };
                last_positive = if counted { c } else { last_positive };
                total
            }));
        sampler.last_positive = last_positive;
        if !(total.is_finite() && total > 0.0) {
            sampler.cumulative.clear();
        }
        sampler
    }

    /// The cumulative weights' allocation, for the next [`Sampler::new_in`].
    pub fn into_buffer(self) -> Vec<f64> {
        self.cumulative
    }

    /// True when draws are uniform over the area (asked for, or fallen back to).
    pub fn is_uniform(&self) -> bool {
        self.cumulative.is_empty()
    }

    /// The cell of the next importance draw, `None` when sampling uniformly.
    pub fn sample_cell<R: Rng + ?Sized>(&self, rng: &mut R) -> Option<usize> {
        let total = *self.cumulative.last()?;
        let u = total * rng.random::<f64>();
        // The first cell whose cumulative weight exceeds u: zero-weight cells
        // repeat their predecessor's total and are never chosen.
        let cell = self.cumulative.partition_point(|&c| c <= u);
        Some(cell.min(self.last_positive))
    }

    /// A configuration: a position (importance-drawn cell, uniform inside it;
    /// or uniform over the area) and a uniform heading in `(-pi, pi]`.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Pose {
        let (x, y) = match self.sample_cell(rng) {
            Some(cell) => {
                let (ix, iy) = (cell % self.grid.nx, cell / self.grid.nx);
                (
                    (ix as f64 + rng.random::<f64>()) * self.grid.cell_w,
                    (iy as f64 + rng.random::<f64>()) * self.grid.cell_h,
                )
            }
            None => (
                uniform_in(rng, 0.0, self.width),
                uniform_in(rng, 0.0, self.height),
            ),
        };
        let theta = wrap_angle(uniform_in(rng, -PI, PI));
        Pose { x, y, theta }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec2;
    use crate::rng::{stream_at, Stream};

    /// Chi-square critical value at 0.999 for 7 degrees of freedom.
    const CHI2_7_999: f64 = 24.322;

    #[test]
    fn importance_draws_follow_the_weights() {
        let grid = Grid::new(40.0, 20.0, 4, 2);
        let weights = [0.1, 0.9, 0.3, 0.6, 1.0, 0.2, 0.75, 0.45];
        let sampler = Sampler::new(&grid, 40.0, 20.0, &weights, PlannerSampling::Importance);
        let mut rng = stream_at(11, Stream::Planner as u64);
        let n = 20_000;
        let mut counts = [0usize; 8];
        for _ in 0..n {
            let pose = sampler.sample(&mut rng);
            let p = Vec2::new(pose.x, pose.y);
            assert!(p.x >= 0.0 && p.x < 40.0 && p.y >= 0.0 && p.y < 20.0);
            assert!(pose.theta > -PI && pose.theta <= PI);
            counts[grid.cell_of(p)] += 1;
        }
        let total: f64 = weights.iter().sum();
        let chi2: f64 = counts
            .iter()
            .zip(weights)
            .map(|(&o, w)| {
                let e = n as f64 * w / total;
                (o as f64 - e).powi(2) / e
            })
            .sum();
        assert!(chi2 < CHI2_7_999, "chi-square {chi2}, counts {counts:?}");
    }

    #[test]
    fn a_wrong_model_fails_the_same_test() {
        // The test has power: uniform draws are rejected against these weights.
        let grid = Grid::new(40.0, 20.0, 4, 2);
        let weights = [0.1, 0.9, 0.3, 0.6, 1.0, 0.2, 0.75, 0.45];
        let sampler = Sampler::new(&grid, 40.0, 20.0, &weights, PlannerSampling::Uniform);
        let mut rng = stream_at(11, Stream::Planner as u64);
        let mut counts = [0usize; 8];
        for _ in 0..20_000 {
            let pose = sampler.sample(&mut rng);
            counts[grid.cell_of(Vec2::new(pose.x, pose.y))] += 1;
        }
        let total: f64 = weights.iter().sum();
        let chi2: f64 = counts
            .iter()
            .zip(weights)
            .map(|(&o, w)| {
                let e = 20_000.0 * w / total;
                (o as f64 - e).powi(2) / e
            })
            .sum();
        assert!(chi2 > 10.0 * CHI2_7_999, "{chi2}");
    }

    #[test]
    fn a_reused_buffer_draws_as_a_fresh_sampler() {
        let grid = Grid::new(40.0, 20.0, 4, 2);
        let good = [0.1, 0.9, 0.3, 0.6, 1.0, 0.2, 0.75, 0.45];
        let bad = [f64::NAN, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut buffer = vec![7.0; 50];
        for (weights, mode) in [
            (&good, PlannerSampling::Importance),
            (&bad, PlannerSampling::Importance),
            (&good, PlannerSampling::Uniform),
            (&good, PlannerSampling::Importance),
        ] {
            let fresh = Sampler::new(&grid, 40.0, 20.0, weights, mode);
            let reused = Sampler::new_in(&grid, 40.0, 20.0, weights, mode, buffer);
            assert_eq!(reused.is_uniform(), fresh.is_uniform());
            let (mut a, mut b) = (stream_at(4, 0), stream_at(4, 0));
            for _ in 0..100 {
                assert_eq!(reused.sample(&mut a), fresh.sample(&mut b));
            }
            buffer = reused.into_buffer();
        }
    }

    #[test]
    fn zero_weight_cells_are_never_drawn() {
        let grid = Grid::new(30.0, 10.0, 3, 1);
        let sampler = Sampler::new(
            &grid,
            30.0,
            10.0,
            &[0.0, 2.0, 0.0],
            PlannerSampling::Importance,
        );
        let mut rng = stream_at(2, Stream::Planner as u64);
        for _ in 0..2000 {
            assert_eq!(sampler.sample_cell(&mut rng), Some(1));
            let x = sampler.sample(&mut rng).x;
            assert!((10.0..20.0).contains(&x), "{x}");
        }
    }

    #[test]
    fn all_zero_or_bad_weights_fall_back_to_uniform() {
        let grid = Grid::new(30.0, 10.0, 3, 1);
        for weights in [
            vec![0.0, 0.0, 0.0],
            vec![f64::NAN, -1.0, 0.0],
            vec![1.0, 1.0],
        ] {
            let s = Sampler::new(&grid, 30.0, 10.0, &weights, PlannerSampling::Importance);
            assert!(s.is_uniform(), "{weights:?}");
            let mut rng = stream_at(3, Stream::Planner as u64);
            let mut seen = [false; 3];
            for _ in 0..300 {
                assert_eq!(s.sample_cell(&mut rng), None);
                let p = s.sample(&mut rng);
                seen[grid.cell_of(Vec2::new(p.x, p.y))] = true;
            }
            assert_eq!(seen, [true; 3]);
        }
    }
}
