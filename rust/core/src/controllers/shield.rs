//! A safety filter for controls chosen elsewhere ([`Shield`]): a learned
//! actor's controls pass the collision checks the scripted controllers make
//! before they reach the car, so that no agent ever pins itself on a wall.
//!
//! A control is kept, bit for bit, when one step of it is free and ends at a
//! live pose (a free full-lock circle: from there the car can always keep
//! clear, so the filter never runs out of safe controls). Otherwise the filter
//! takes the nearest safe control, in the action's normalised units, of a
//! fixed list: the asked speed, top speed, half speed and a stop, each with the
//! asked steering and nine steering values from full left to full right. From
//! a pose that is not live (none of them is safe) it takes the nearest control
//! whose step is at least free, and else stops. Everything depends on the
//! agent's observed pose and the episode's obstacles alone.

use super::{observed_pose, Checker};
use crate::config::{ActionMode, Config};
use crate::dynamics::{Control, Pose};
use crate::error::{CoreError, Result};
use crate::sim::Simulator;

/// Steering values of the fallback list, normalised (full right to full left).
const STEERS: [f64; 9] = [-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0];
/// Speeds of the fallback list besides the asked one, normalised: top, half
/// and the slowest (`v_min`, a stop without reverse).
const SPEEDS: [f64; 3] = [1.0, 0.0, -1.0];
/// Room, m, beyond one step and a full-lock circle's diameter, that makes any
/// control safe without checking it: far above the checks' own margins
/// (0.1 m at the edges, 0.15 m for live circles).
const FAR_MARGIN: f64 = 1.0;

/// The safety filter of one config's car (see the module docs).
#[derive(Debug, Clone)]
pub struct Shield {
    checker: Checker,
    v_min: f64,
    v_max: f64,
    phi_max: f64,
    dt: f64,
    /// Normalised candidates of the current decision, nearest first.
    candidates: Vec<(f64, [f64; 2])>,
}

impl Shield {
    pub fn new(config: &Config) -> Shield {
        Shield {
            checker: Checker::new(config),
            v_min: config.v_min,
            v_max: config.v_max,
            phi_max: config.phi_max,
            dt: config.dt,
            candidates: Vec::with_capacity(STEERS.len() * (SPEEDS.len() + 1) + 4),
        }
    }

    /// The control of normalised `(speed, steer)` in `[-1, 1]`: the env's map.
    fn control(&self, [speed, steer]: [f64; 2]) -> Control {
        let (mid, half) = (
            (self.v_max + self.v_min) / 2.0,
            (self.v_max - self.v_min) / 2.0,
        );
        Control {
            v: mid + half * speed.clamp(-1.0, 1.0),
            phi: self.phi_max * steer.clamp(-1.0, 1.0),
        }
    }

    /// The normalised `(speed, steer)` to drive from `pose` instead of
    /// `wanted`, or `None` when `wanted` is safe and is kept as it is.
    pub fn safe(&mut self, pose: Pose, wanted: [f64; 2]) -> Option<[f64; 2]> {
        let wanted = wanted.map(|a| a.clamp(-1.0, 1.0));
        let control = self.control(wanted);
        // Far from everything a step ends within |v| dt of the pose and its
        // circle within one diameter of that: safe, as the checks would find
        // (most steps of an episode; the checks are the filter's cost).
        let reach = control.v.abs() * self.dt + 2.0 * self.checker.radius() + FAR_MARGIN;
        if reach.is_finite() && self.checker.world().clearance(pose.position()) >= reach {
            return None;
        }
        if self.checker.is_safe(pose, control, 1, 1) {
            return None;
        }
        self.candidates.clear();
        for speed in std::iter::once(wanted[0]).chain(SPEEDS) {
            for steer in std::iter::once(wanted[1]).chain(STEERS) {
                let gap = (speed - wanted[0]).powi(2) + (steer - wanted[1]).powi(2);
                self.candidates.push((gap, [speed, steer]));
            }
        }
        // stable: equal gaps keep the list's order, so the choice is fixed
        self.candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut candidates = std::mem::take(&mut self.candidates);
        let safe = candidates
            .iter()
            .find(|(_, c)| self.checker.is_safe(pose, self.control(*c), 1, 1))
            .or_else(|| {
                candidates
                    .iter()
                    .find(|(_, c)| self.checker.free_steps(pose, self.control(*c), 1) >= 1)
            })
            .map(|&(_, c)| c);
        candidates.clear();
        self.candidates = candidates;
        // the slowest straight control: a stop without reverse
        Some(safe.unwrap_or([-1.0, 0.0]))
    }

    /// Filters the normalised actions of `agents` of `sim` in place: row `k`
    /// of `actions` (the width of the config's `action_mode`) is agent
    /// `agents[k]`'s. Rows that
    /// ask for the planner (hybrid mode, third entry above 0) and rows with a
    /// NaN or an infinity (the env refuses them with its own message) are left
    /// as they are; so is every row whose control is safe.
    pub fn filter(&mut self, sim: &Simulator, agents: &[usize], actions: &mut [f32]) -> Result<()> {
        let mode = sim.config().action_mode;
        let width = match mode {
            ActionMode::Control | ActionMode::Hybrid => mode.width(),
            ActionMode::Discrete => {
                return Err(CoreError::InvalidAction(
                    "the shield filters continuous actions (action_mode \"control\" or \
                     \"hybrid\"), not \"discrete\""
                        .into(),
                ))
            }
        };
        let n = sim.config().n_agents;
        if actions.len() != agents.len() * width {
            return Err(CoreError::InvalidAction(format!(
                "{} action numbers for {} agents; expected {} ({width} per agent)",
                actions.len(),
                agents.len(),
                agents.len() * width
            )));
        }
        if let Some(&bad) = agents.iter().find(|&&a| a >= n) {
            return Err(CoreError::InvalidAction(format!(
                "agent index {bad} is out of range; the env has {n} agents (0 to {})",
                n.saturating_sub(1)
            )));
        }
        self.checker.set_obstacles(&sim.world().obstacles);
        for (row, &agent) in actions.chunks_exact_mut(width).zip(agents) {
            if !row.iter().all(|a| a.is_finite()) || (width == 3 && row[2] > 0.0) {
                continue;
            }
            let wanted = [row[0] as f64, row[1] as f64];
            if let Some([speed, steer]) = self.safe(observed_pose(sim, agent), wanted) {
                row[0] = speed as f32;
                row[1] = steer as f32;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn shield() -> Shield {
        Shield::new(&Config::default())
    }

    #[test]
    fn hybrid_rows_that_plan_and_non_finite_rows_are_left_alone() {
        let sim = Simulator::new(Config::default()).unwrap();
        let mut s = shield();
        let mut actions = vec![1.0_f32, 0.0, 0.5, f32::NAN, 0.0, -1.0];
        let before = actions.clone();
        s.filter(&sim, &[0, 1], &mut actions).unwrap();
        assert_eq!(actions[..3], before[..3]);
        assert!(actions[3].is_nan() && actions[4..] == before[4..]);
    }

    #[test]
    fn a_safe_control_in_the_open_is_kept() {
        let mut s = shield();
        assert_eq!(s.safe(Pose::new(75.0, 50.0, 0.0), [0.3, -0.2]), None);
    }

    #[test]
    fn driving_into_a_wall_is_turned_away_and_the_new_control_is_safe() {
        let mut s = shield();
        // heading straight at the right wall from a live pose, nearer and nearer:
        // where top speed ahead stops being safe, the shield steers
        let straight = [1.0, 0.0];
        let pose = (0..200)
            .map(|k| Pose::new(149.0 - 0.1 * k as f64, 50.0, 0.0))
            .find(|&p| s.checker.is_live(p) && s.safe(p, straight).is_some())
            .expect("some live pose facing the wall is one step from danger");
        let chosen = s.safe(pose, straight).unwrap();
        assert!(chosen[1] != 0.0, "it steers: {chosen:?}");
        let control = s.control(chosen);
        assert!(s.checker.is_safe(pose, control, 1, 1));
    }

    #[test]
    fn the_far_test_agrees_with_the_checks() {
        // wherever the shortcut keeps a control, the full checks keep it too
        let mut s = shield();
        let mut kept = 0;
        for k in 0..4000 {
            let (x, y) = (1.0 + (k % 80) as f64 * 1.86, 1.0 + (k / 80) as f64 * 1.96);
            let pose = Pose::new(x, y, k as f64 * 0.37);
            let wanted = [
                ((k * 7) % 21) as f64 / 10.0 - 1.0,
                ((k * 3) % 21) as f64 / 10.0 - 1.0,
            ];
            let control = s.control(wanted);
            let reach = control.v.abs() * s.dt + 2.0 * s.checker.radius() + FAR_MARGIN;
            if s.checker.world().clearance(pose.position()) >= reach {
                kept += 1;
                assert!(
                    s.checker.is_safe(pose, control, 1, 1),
                    "{pose:?} {wanted:?}"
                );
            }
        }
        assert!(kept > 1000);
    }

    #[test]
    fn filtered_cars_never_hit_a_wall_from_a_live_start() {
        // Every step asks for top speed straight ahead: the worst a policy can do.
        let config = Config::default();
        let mut s = Shield::new(&config);
        let mut pose = Pose::new(140.0, 90.0, FRAC_PI_2 / 2.0);
        assert!(s.checker.is_live(pose));
        for _ in 0..400 {
            let wanted = [1.0, 0.0];
            let chosen = s.safe(pose, wanted).unwrap_or(wanted);
            let control = s.control(chosen);
            assert!(s.checker.is_safe(pose, control, 1, 1), "at {pose:?}");
            let step = s
                .checker
                .world()
                .drive(pose, control, config.dt, config.wheelbase);
            assert!(!step.blocked, "hit at {pose:?}");
            pose = s.checker.end(pose, control, 1);
        }
    }

    #[test]
    fn bad_rows_are_refused_with_the_sizes() {
        let control = Config {
            action_mode: ActionMode::Control,
            ..Config::default()
        };
        let sim = Simulator::new(control.clone()).unwrap();
        let mut s = Shield::new(&control);
        let mut actions = vec![0.0_f32; 5];
        let err = s.filter(&sim, &[0, 1], &mut actions);
        assert!(err.unwrap_err().to_string().contains("expected 4"));
        let mut actions = vec![0.0_f32; 2];
        let err = s.filter(&sim, &[6], &mut actions);
        assert!(err.unwrap_err().to_string().contains("out of range"));
        let discrete = Config {
            action_mode: ActionMode::Discrete,
            ..Config::default()
        };
        let sim = Simulator::new(discrete).unwrap();
        let mut actions = vec![0.0_f32; 2];
        let err = s.filter(&sim, &[0], &mut actions);
        assert!(err.unwrap_err().to_string().contains("discrete"));
    }
}
