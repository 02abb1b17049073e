//! Greedy look-ahead on the agent's own uncertainty map, without cooperation.
//!
//! At every step each agent scores every control primitive held for
//! `horizon` steps along the car's exact arc: the sum of `eta` (its own map
//! `U_i`) over the distinct cells whose centre comes within `sensor_radius` of
//! the arc's points (taken `samples_per_step` times a step). The wall rule is
//! lexicographic: a rollout that is not free, or that leaves the car after
//! some step where it could not circle clear of everything (not live), ranks
//! below every safe one; when none is safe, `fallback_rank` (`checker.rs`) decides.
//! The agent drives the first step of the best primitive and decides again at
//! the next step. Nothing is random: ties go to moving before stopping, then
//! to straighter steering.
//!
//! With a prior map (the `hotspots` scenario, given by
//! [`Controller::set_prior`]), each cell's `eta` is weighted by the prior's
//! probability of a target there relative to a flat prior (`p_c * cells`), so
//! that the agent heads for uncertain cells where targets are likely.

use super::{
    check_agent, eta_weight, fallback_rank, Action, Checker, Codec, Command, Controller, OwnView,
};
use crate::action::{ActionMode, CONTROL_PRIMITIVES};
use crate::config::Config;
use crate::dynamics::{yaw_rate, Control, Pose};
use crate::error::{CoreError, Result};
use crate::geometry::Vec2;
use crate::grid::Grid;

/// `x.floor()` without the library call (no SSE4.1 on the baseline target).
fn floor(x: f64) -> f64 {
    if x.abs() >= 4.5e15 || x.is_nan() {
        return x.floor();
    }
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()`, as [`floor`].
fn ceil(x: f64) -> f64 {
    -floor(-x)
}

/// Largest `horizon * samples_per_step`: arc points scored per primitive.
pub const MAX_SAMPLES: usize = 10_000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GreedySettings {
    /// Steps each primitive is rolled out, `>= 1`.
    pub horizon: usize,
    /// Arc points per step scored against the cells, `>= 1`.
    pub samples_per_step: usize,
}

impl Default for GreedySettings {
    fn default() -> Self {
        GreedySettings {
            horizon: 4,
            samples_per_step: 1,
        }
    }
}

/// The greedy look-ahead for every agent of one config.
#[derive(Debug, Clone)]
pub struct Greedy {
    checker: Checker,
    grid: Grid,
    sensor_radius: f64,
    settings: GreedySettings,
    n_agents: usize,
    /// Every primitive as the action mode drives it.
    options: Vec<Command>,
    /// How each option's rollout is swept.
    sweeps: Vec<Sweep>,
    /// Tie-breaks, far below one cell's `eta`.
    tie_break: Vec<f64>,
    /// Per cell, the prior's weight `p_c * cells`; empty without a prior.
    prior_weight: Vec<f64>,
    /// Reused buffers of one decision.
    scratch: Scratch,
}

/// One option's rollout from any pose: its arc sampled `samples_per_step`
/// times a step by turning the heading a fixed angle at a time (one `sin_cos`
/// per decision, as [`crate::dynamics::Arc::positions_every`] does).
#[derive(Debug, Clone, Copy)]
struct Sweep {
    /// The turn of the heading per sample, and its sine and cosine.
    turn: f64,
    turn_sin: f64,
    turn_cos: f64,
    /// `v / omega` (m), or `None` for a straight line.
    radius: Option<f64>,
    /// Metres per sample along a straight line.
    advance: f64,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    /// The sample points of the rollout being scored.
    points: Vec<Vec2>,
    /// Its states after each step, and the sine and cosine of their headings.
    states: Vec<Pose>,
    headings: Vec<(f64, f64)>,
    /// Per row of cells, the prefix sums of the map's weights (`nx + 1` each).
    prefix: Vec<f64>,
    /// The x-intervals one row's cell centres must fall in to be swept.
    intervals: Vec<(f64, f64)>,
}

impl Greedy {
    pub fn new(config: &Config, mode: ActionMode, settings: GreedySettings) -> Result<Greedy> {
        let samples = settings.horizon.checked_mul(settings.samples_per_step);
        if settings.horizon < 1
            || settings.samples_per_step < 1
            || samples.is_none_or(|s| s > MAX_SAMPLES)
        {
            return Err(CoreError::config(
                "horizon, samples_per_step",
                format!("{}, {}", settings.horizon, settings.samples_per_step),
                format!("ints >= 1 with horizon * samples_per_step <= {MAX_SAMPLES}"),
            ));
        }
        let codec = Codec::new(mode, config);
        let mut options: Vec<Command> = (0..codec.primitives().len())
            .map(|k| match mode {
                ActionMode::Discrete => codec.command(Action::Discrete(k)),
                ActionMode::Control | ActionMode::Hybrid => codec.encode(codec.primitives()[k]),
            })
            .collect();
        if config.v_min < 0.0 && mode != ActionMode::Discrete {
            // The car can reverse: each moving primitive backwards too, at the
            // same share of the reverse range (a car facing a wall backs away).
            let backwards: Vec<Command> = CONTROL_PRIMITIVES
                .iter()
                .filter(|&&(speed, _)| speed > 0.0)
                .map(|&(speed, steer)| {
                    codec.encode(Control {
                        v: speed * config.v_min,
                        phi: steer * config.phi_max,
                    })
                })
                .collect();
            options.extend(backwards);
        }
        let tie_break = options
            .iter()
            .map(|o| 1e-6 * o.control.v / config.v_max.max(1e-9) - 1e-7 * o.control.phi.abs())
            .collect();
        let spacing = config.dt / settings.samples_per_step as f64;
        let sweeps = options
            .iter()
            .map(|o| {
                let omega = yaw_rate(o.control, config.wheelbase);
                // as Arc treats it: below this yaw rate, a straight line
                let straight = omega.abs() < 1e-12;
                let turn = if straight { 0.0 } else { omega * spacing };
                let (turn_sin, turn_cos) = turn.sin_cos();
                Sweep {
                    turn,
                    turn_sin,
                    turn_cos,
                    radius: (!straight).then(|| o.control.v / omega),
                    advance: o.control.v * spacing,
                }
            })
            .collect();
        let grid = Grid::new(config.width, config.height, config.grid[0], config.grid[1]);
        Ok(Greedy {
            checker: Checker::new(config),
            grid,
            sensor_radius: config.sensor_radius,
            settings,
            n_agents: config.n_agents,
            options,
            sweeps,
            tie_break,
            prior_weight: Vec::new(),
            scratch: Scratch::default(),
        })
    }

    pub fn settings(&self) -> GreedySettings {
        self.settings
    }

    /// Option `k`'s rollout from `pose` (whose heading has sine `sin0` and
    /// cosine `cos0`) into the scratch buffers: its sample points, and its
    /// state and heading after each step.
    fn sweep(&mut self, pose: Pose, sin0: f64, cos0: f64, k: usize) {
        let sweep = self.sweeps[k];
        let GreedySettings {
            horizon,
            samples_per_step,
        } = self.settings;
        let Scratch {
            points,
            states,
            headings,
            ..
        } = &mut self.scratch;
        points.clear();
        states.clear();
        headings.clear();
        let (mut sin, mut cos) = (sin0, cos0);
        let mut in_step = 0;
        for j in 1..=horizon * samples_per_step {
            let p = match sweep.radius {
                None => {
                    let d = sweep.advance * j as f64;
                    Vec2::new(pose.x + d * cos0, pose.y + d * sin0)
                }
                Some(radius) => {
                    (sin, cos) = (
                        sin * sweep.turn_cos + cos * sweep.turn_sin,
                        cos * sweep.turn_cos - sin * sweep.turn_sin,
                    );
                    Vec2::new(
                        pose.x + radius * (sin - sin0),
                        pose.y - radius * (cos - cos0),
                    )
                }
            };
            points.push(p);
            in_step += 1;
            if in_step == samples_per_step {
                in_step = 0;
                states.push(Pose::new(p.x, p.y, pose.theta + sweep.turn * j as f64));
                headings.push((sin, cos));
            }
        }
    }

    /// The `eta` of the distinct cells the sensor sweeps along the rollout in
    /// the scratch buffers: the cells whose centre comes within
    /// `sensor_radius` of a sample point. Row by row, a point sweeps the
    /// centres in one x-interval; the union of the intervals is summed from
    /// the row's prefix sums (see [`Greedy::weigh`]).
    fn gain(&mut self) -> f64 {
        let Scratch {
            points,
            prefix,
            intervals,
            ..
        } = &mut self.scratch;
        let grid = self.grid;
        let (r, nx) = (self.sensor_radius, grid.nx);
        let r2 = r * r;
        let (low, high) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                (l.min(p.y), h.max(p.y))
            });
        // rows whose centre is within r of some point's y
        let first = ceil((low - r) / grid.cell_h - 0.5).max(0.0);
        let last = floor((high + r) / grid.cell_h - 0.5).min(grid.ny as f64 - 1.0);
        if first > last {
            return 0.0;
        }
        let sum = |row: &[f64], (a, b): (f64, f64)| {
            let lo = ceil(a / grid.cell_w - 0.5).max(0.0);
            let hi = floor(b / grid.cell_w - 0.5).min(nx as f64 - 1.0);
            if lo <= hi {
                row[hi as usize + 1] - row[lo as usize]
            } else {
                0.0
            }
        };
        let mut gain = 0.0;
        for j in first as usize..=last as usize {
            let y = (j as f64 + 0.5) * grid.cell_h;
            intervals.clear();
            // Consecutive points are close: their intervals usually overlap
            // in a chain, and then the union is one interval.
            let mut chained = true;
            let mut hull = (f64::INFINITY, f64::NEG_INFINITY);
            for p in points.iter() {
                let w2 = r2 - (y - p.y) * (y - p.y);
                if w2 >= 0.0 {
                    let w = w2.sqrt();
                    let interval = (p.x - w, p.x + w);
                    if let Some(&(a, b)) = intervals.last() {
                        chained &= interval.0 <= b && a <= interval.1;
                    }
                    hull = (hull.0.min(interval.0), hull.1.max(interval.1));
                    intervals.push(interval);
                } else {
                    chained &= intervals.is_empty();
                }
            }
            if intervals.is_empty() {
                continue;
            }
            let row = &prefix[j * (nx + 1)..(j + 1) * (nx + 1)];
            if chained {
                gain += sum(row, hull);
                continue;
            }
            intervals.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            let mut union = intervals[0];
            for &(a, b) in &intervals[1..] {
                if a <= union.1 {
                    union.1 = union.1.max(b);
                } else {
                    gain += sum(row, union);
                    union = (a, b);
                }
            }
            gain += sum(row, union);
        }
        gain
    }

    /// The prefix sums, row by row, of the map's weights in `[0, 1]`.
    fn weigh(&mut self, eta: &[f32]) {
        let nx = self.grid.nx;
        let prefix = &mut self.scratch.prefix;
        prefix.clear();
        if self.prior_weight.len() == eta.len() {
            for (row, weights) in eta.chunks(nx).zip(self.prior_weight.chunks(nx)) {
                let mut total = 0.0;
                prefix.push(0.0);
                for (&e, &w) in row.iter().zip(weights) {
                    total += eta_weight(e) * w;
                    prefix.push(total);
                }
            }
            return;
        }
        for row in eta.chunks(nx) {
            let mut total = 0.0;
            prefix.push(0.0);
            for &e in row {
                total += eta_weight(e);
                prefix.push(total);
            }
        }
    }

    /// The gain of option `k`'s rollout from `pose` (a fresh sweep).
    #[cfg(test)]
    fn gain_of(&mut self, pose: Pose, k: usize, eta: &[f32]) -> f64 {
        let (sin, cos) = pose.theta.sin_cos();
        self.weigh(eta);
        self.sweep(pose, sin, cos, k);
        self.gain()
    }

    /// True when the rollout in the scratch buffers is free and every step
    /// of it ends live.
    fn rollout_is_safe(&mut self, pose: Pose, control: Control) -> bool {
        let Scratch {
            states, headings, ..
        } = &self.scratch;
        if !self.checker.edge_is_free(pose, control, states) {
            return false;
        }
        states
            .iter()
            .zip(headings)
            .all(|(&s, &(sin, cos))| self.checker.is_live_heading(s, sin, cos))
    }
}

impl Controller for Greedy {
    fn n_agents(&self) -> usize {
        self.n_agents
    }

    fn uses_map(&self) -> bool {
        true
    }

    fn checker_mut(&mut self) -> Option<&mut Checker> {
        Some(&mut self.checker)
    }

    fn reset(&mut self, _seed: u64) {}

    fn set_prior(&mut self, prior: Option<&[f64]>) {
        self.prior_weight.clear();
        if let Some(prior) = prior.filter(|p| p.len() == self.grid.len()) {
            let cells = prior.len() as f64;
            // Non-finite or negative entries weigh nothing.
            self.prior_weight.extend(prior.iter().map(|&p| {
                if p.is_finite() && p > 0.0 {
                    p * cells
                } else {
                    0.0
                }
            }));
        }
    }

    fn restart(&mut self) {}

    fn command(&mut self, agent: usize, view: &OwnView) -> Result<Command> {
        check_agent(agent, self.n_agents)?;
        if view.eta.len() != self.grid.len() {
            return Err(CoreError::InvalidAction(format!(
                "the greedy controller needs the agent's own map of {} cells, got {}",
                self.grid.len(),
                view.eta.len()
            )));
        }
        let pose = view.pose;
        let (sin0, cos0) = pose.theta.sin_cos();
        self.weigh(view.eta);
        let mut best: Option<(f64, usize)> = None;
        for k in 0..self.options.len() {
            self.sweep(pose, sin0, cos0, k);
            if !self.rollout_is_safe(pose, self.options[k].control) {
                continue;
            }
            let score = self.gain() + self.tie_break[k];
            if best.is_none_or(|(b, _)| score > b) {
                best = Some((score, k));
            }
        }
        let k = match best {
            Some((_, k)) => k,
            None => {
                // no safe rollout: the fallback order of the other controllers
                let mut fallback = (f64::NEG_INFINITY, 0);
                for k in 0..self.options.len() {
                    let rank = fallback_rank(&mut self.checker, pose, self.options[k].control);
                    if rank > fallback.0 {
                        fallback = (rank, k);
                    }
                }
                fallback.1
            }
        };
        Ok(self.options[k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Simulator;

    fn greedy(mode: ActionMode) -> Greedy {
        Greedy::new(&Config::default(), mode, GreedySettings::default()).unwrap()
    }

    #[test]
    fn it_heads_for_the_uncertain_cells() {
        // Facing east in the middle; only the cells up-left (north-east ahead
        // and to the left) are uncertain.
        let config = Config::default();
        let grid = Grid::new(150.0, 100.0, 20, 10);
        let pose = Pose::new(75.0, 50.0, 0.0);
        for (side, want) in [(1.0, 1.0), (-1.0, -1.0)] {
            let eta: Vec<f32> = (0..grid.len())
                .map(|c| {
                    let p = grid.centre(c);
                    let ahead = p.x > 80.0 && p.x < 110.0;
                    let beside = side * (p.y - 50.0) > 15.0;
                    if ahead && beside {
                        1.0
                    } else {
                        0.0
                    }
                })
                .collect();
            for mode in [ActionMode::Hybrid, ActionMode::Discrete] {
                let mut g = greedy(mode);
                let c = g.command(0, &OwnView { pose, eta: &eta }).unwrap();
                assert_eq!(c.control.v, config.v_max, "{mode:?}");
                assert_eq!(c.control.phi.signum(), want, "{mode:?} side {side}");
                // and it is the rollout with the highest gain
                let best = (0..g.options.len())
                    .map(|k| g.gain_of(pose, k, &eta))
                    .fold(0.0, f64::max);
                let k = g.options.iter().position(|o| *o == c).unwrap();
                assert_eq!(g.gain_of(pose, k, &eta), best);
            }
        }
        // A flat map: straight on at full speed.
        let flat = vec![1.0f32; grid.len()];
        let c = greedy(ActionMode::Control)
            .command(0, &OwnView { pose, eta: &flat })
            .unwrap();
        assert_eq!((c.control.v, c.control.phi), (config.v_max, 0.0));
    }

    #[test]
    fn the_gain_is_the_eta_of_the_cells_within_the_sensor_radius_of_the_rollout() {
        use rand::Rng;
        let mut rng = crate::rng::stream(1, crate::rng::Stream::Controls);
        for samples_per_step in [1, 3] {
            let settings = GreedySettings {
                horizon: 5,
                samples_per_step,
            };
            let config = Config {
                sensor_radius: 12.0,
                grid: [17, 9],
                ..Config::default()
            };
            let mut g = Greedy::new(&config, ActionMode::Control, settings).unwrap();
            let eta: Vec<f32> = (0..g.grid.len()).map(|_| rng.random::<f32>()).collect();
            for _ in 0..200 {
                let pose = Pose::new(
                    rng.random_range(0.0..150.0),
                    rng.random_range(0.0..100.0),
                    rng.random_range(-3.2..3.2),
                );
                let k = rng.random_range(0..g.options.len());
                let gain = g.gain_of(pose, k, &eta);
                let arc = crate::dynamics::Arc::new(pose, g.options[k].control, config.wheelbase);
                let mut swept = vec![false; g.grid.len()];
                let spacing = config.dt / samples_per_step as f64;
                for p in arc.positions_every(spacing, 5 * samples_per_step) {
                    g.grid.for_cells_within(p, 12.0, |c| swept[c] = true);
                }
                let expected: f64 = (0..swept.len())
                    .filter(|&c| swept[c])
                    .map(|c| eta[c] as f64)
                    .sum();
                assert!(
                    (gain - expected).abs() < 1e-9,
                    "{pose:?} option {k}: {gain} {expected}"
                );
            }
        }
    }

    #[test]
    fn floor_and_ceil_are_the_library_ones() {
        for x in [
            0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.999, -2.999, 1e15, -7e15, 1e300, -1e-300,
        ] {
            assert_eq!(floor(x), x.floor(), "{x}");
            assert_eq!(ceil(x), x.ceil(), "{x}");
        }
        assert!(floor(f64::NAN).is_nan() && ceil(f64::INFINITY) == f64::INFINITY);
    }

    #[test]
    fn the_uncertain_corner_behind_a_wall_is_not_worth_hitting_it() {
        // 10 m from the east wall and facing it, all the uncertainty next to
        // the wall: the straight rollout would sweep most of it, but it would
        // end against the wall, so it turns instead.
        let grid = Grid::new(150.0, 100.0, 20, 10);
        let eta: Vec<f32> = (0..grid.len())
            .map(|c| if grid.centre(c).x > 140.0 { 1.0 } else { 0.0 })
            .collect();
        let pose = Pose::new(140.0, 50.0, 0.0);
        let mut g = greedy(ActionMode::Discrete);
        let c = g.command(0, &OwnView { pose, eta: &eta }).unwrap();
        let mut checker = Checker::new(&Config::default());
        assert!(checker.is_free(pose, c.control, 1));
        assert!(checker.is_live(checker.end(pose, c.control, 1)));
    }

    #[test]
    fn episodes_keep_off_walls_and_obstacles() {
        for preset in ["default", "obstacles"] {
            let config = Config {
                n_agents: 8,
                max_steps: 300,
                ..Config::preset(preset).unwrap()
            };
            let mut sim = Simulator::new(config.clone()).unwrap();
            let mut g =
                Greedy::new(&config, ActionMode::Hybrid, GreedySettings::default()).unwrap();
            for seed in 0..3 {
                sim.reset(seed).unwrap();
                let mut hits = 0;
                while !sim.is_done() {
                    let controls = g.controls(&sim).unwrap();
                    hits += sim
                        .step(&controls)
                        .unwrap()
                        .obstacle_collisions
                        .iter()
                        .sum::<u32>();
                }
                assert_eq!(hits, 0, "{preset} seed {seed}");
            }
        }
    }

    #[test]
    fn bad_settings_and_maps_are_refused() {
        let config = Config::default();
        for (horizon, samples_per_step) in [(0, 1), (1, 0), (10_001, 1), (usize::MAX, 2)] {
            let settings = GreedySettings {
                horizon,
                samples_per_step,
            };
            assert!(Greedy::new(&config, ActionMode::Control, settings).is_err());
        }
        let mut g = greedy(ActionMode::Control);
        let pose = Pose::new(75.0, 50.0, 0.0);
        assert!(g
            .command(
                0,
                &OwnView {
                    pose,
                    eta: &[0.5; 7]
                }
            )
            .is_err());
        assert!(g
            .command(
                6,
                &OwnView {
                    pose,
                    eta: &[0.5; 200]
                }
            )
            .is_err());
    }
}
