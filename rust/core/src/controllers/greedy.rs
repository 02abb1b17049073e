//! Greedy look-ahead on the agent's own uncertainty map, without cooperation.
//!
//! At every step each agent scores every control primitive held for
//! `horizon` steps along the car's exact arc: the sum of `eta` (its own map
//! `U_i`) over the distinct cells whose centre comes within `sensor_radius` of
//! the arc's points (taken `samples_per_step` times a step). The wall rule is
//! lexicographic: a rollout that is not free, or that leaves the car after
//! some step where it could not circle clear of everything (not live), ranks
//! below every safe one; when none is safe, [`super::fallback_rank`] decides.
//! The agent drives the first step of the best primitive and decides again at
//! the next step. Nothing is random: ties go to moving before stopping, then
//! to straighter steering.

use super::{
    check_agent, eta_weight, fallback_rank, Action, Checker, Codec, Command, Controller, OwnView,
};
use crate::action::ActionMode;
use crate::config::Config;
use crate::dynamics::Arc;
use crate::error::{CoreError, Result};
use crate::grid::Grid;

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
    wheelbase: f64,
    dt: f64,
    settings: GreedySettings,
    n_agents: usize,
    /// Every primitive as the action mode drives it.
    options: Vec<Command>,
    /// Tie-breaks, far below one cell's `eta`.
    tie_break: Vec<f64>,
    /// `marks[cell] == generation`: the cell already counts for this rollout.
    marks: Vec<u32>,
    generation: u32,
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
        let options: Vec<Command> = (0..codec.primitives().len())
            .map(|k| match mode {
                ActionMode::Discrete => codec.command(Action::Discrete(k)),
                ActionMode::Control | ActionMode::Hybrid => codec.encode(codec.primitives()[k]),
            })
            .collect();
        let tie_break = options
            .iter()
            .map(|o| 1e-6 * o.control.v / config.v_max.max(1e-9) - 1e-7 * o.control.phi.abs())
            .collect();
        let grid = Grid::new(config.width, config.height, config.grid[0], config.grid[1]);
        Ok(Greedy {
            checker: Checker::new(config),
            grid,
            sensor_radius: config.sensor_radius,
            wheelbase: config.wheelbase,
            dt: config.dt,
            settings,
            n_agents: config.n_agents,
            options,
            tie_break,
            marks: vec![0; grid.len()],
            generation: 0,
        })
    }

    pub fn settings(&self) -> GreedySettings {
        self.settings
    }

    /// The `eta` of the distinct cells the sensor sweeps along option `k`'s rollout.
    fn gain(&mut self, pose: crate::dynamics::Pose, k: usize, eta: &[f32]) -> f64 {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.marks.fill(0);
            self.generation = 1;
        }
        let (generation, marks) = (self.generation, &mut self.marks);
        let GreedySettings {
            horizon,
            samples_per_step,
        } = self.settings;
        let arc = Arc::new(pose, self.options[k].control, self.wheelbase);
        let spacing = self.dt / samples_per_step as f64;
        let mut gain = 0.0;
        for p in arc.positions_every(spacing, horizon * samples_per_step) {
            self.grid.for_cells_within(p, self.sensor_radius, |cell| {
                if marks[cell] != generation {
                    marks[cell] = generation;
                    gain += eta_weight(eta[cell]);
                }
            });
        }
        gain
    }
}

impl Controller for Greedy {
    fn n_agents(&self) -> usize {
        self.n_agents
    }

    fn uses_map(&self) -> bool {
        true
    }

    fn reset(&mut self, _seed: u64) {}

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
        let horizon = self.settings.horizon;
        let mut best: Option<(f64, usize)> = None;
        for k in 0..self.options.len() {
            if !self
                .checker
                .is_safe_every_step(pose, self.options[k].control, horizon)
            {
                continue;
            }
            let score = self.gain(pose, k, view.eta) + self.tie_break[k];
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
    use crate::dynamics::Pose;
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
                    .map(|k| g.gain(pose, k, &eta))
                    .fold(0.0, f64::max);
                let k = g.options.iter().position(|o| *o == c).unwrap();
                assert_eq!(g.gain(pose, k, &eta), best);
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
