//! The paper's random search "modified to include the dynamics": each agent
//! draws a random action and holds it for a random number of steps.
//!
//! A draw is uniform over the action space (speed and steering in `[-1, 1]`;
//! in discrete mode a uniform control primitive), its hold uniform in
//! `hold_steps = [low, high]` inclusive. Without collision checks that is all.
//!
//! Collision aware (the default of the Python policy), a decision tries, in order:
//! 1. up to `attempts` random (action, hold) draws: the first whose arc stays
//!    free for the hold and `lookahead` metres more, and whose end pose is
//!    live, is taken;
//! 2. the same draws without the look-ahead, then the escapes: full lock to
//!    the left, to the right, and straight ahead at top speed, each held `low`
//!    steps (and, when the car can reverse, `v_min < 0`, the same three
//!    backwards at `v_min`): the first that is free and ends live. From a live
//!    pose this always succeeds (driving its free turning circle keeps the car
//!    live), so an agent never drives into a pose it cannot leave, and one
//!    that faces a wall backs away from it when it can reverse;
//! 3. when the agent is not live itself (a start pose, or a user's), no draw
//!    can end live: the candidate that stays free for the most whole steps,
//!    its hold cut to them;
//! 4. when not even one step of any candidate is free (the car faces a wall
//!    it cannot turn away from): the slowest straight control for one step,
//!    standing still when the car can reverse. At `v_min <= 0` (the default 0)
//!    the car stands still rather than pressing into the wall, and draws again
//!    at the next step.
//!
//! Draws are uniform over the action space, so with `v_min < 0` a share
//! `-v_min / (v_max - v_min)` of the continuous draws reverses (the discrete
//! primitives are all forward).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{
    check_agent, read_state, write_state, Action, Checker, Codec, Command, Controller, OwnView,
};
use crate::action::{ActionMode, CONTROL_PRIMITIVES};
use crate::config::Config;
use crate::dynamics::{Control, Pose};
use crate::error::{CoreError, Result};
use crate::rng::stream_at;

/// Agent `i` draws from ChaCha stream `STREAM + i` of the controller's seed,
/// far from the simulator's streams (whose seed may be the same number).
pub const STREAM: u64 = 0x5241_4E44_0000_0000;

/// Largest `hold_steps` bound and `attempts`: keep one decision's work bounded.
pub const MAX_HOLD_STEPS: usize = 100_000;
pub const MAX_ATTEMPTS: usize = 100_000;

/// How random search draws and checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomSearchSettings {
    /// Inclusive range of the steps a control is held, `1 <= low <= high`.
    pub hold_steps: [usize; 2],
    /// Check draws against walls and obstacles (see the module docs).
    pub collision_aware: bool,
    /// Draws tried per decision when collision aware, `>= 1`.
    pub attempts: usize,
    /// Metres an accepted arc must stay free after its hold; `None`: twice
    /// the tightest turning radius `wheelbase / tan(phi_max)`.
    pub lookahead: Option<f64>,
    /// Discrete mode: draws are uniform over the first `choices` primitives
    /// (`1 ..= 11`; all of them in the coopsearch env).
    pub choices: usize,
}

impl Default for RandomSearchSettings {
    fn default() -> Self {
        RandomSearchSettings {
            hold_steps: [2, 20],
            collision_aware: true,
            attempts: 8,
            lookahead: None,
            choices: CONTROL_PRIMITIVES.len(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct AgentState {
    rng: ChaCha8Rng,
    /// The command being held, and for how many more steps.
    current: Option<Command>,
    remaining: usize,
}

/// Random search for every agent of one config.
#[derive(Debug, Clone)]
pub struct RandomSearch {
    codec: Codec,
    settings: RandomSearchSettings,
    /// `None` without collision checks.
    checker: Option<Checker>,
    lookahead: f64,
    /// Below this speed the look-ahead's time stops growing (crawling cars).
    crawl: f64,
    dt: f64,
    v_min: f64,
    v_max: f64,
    phi_max: f64,
    agents: Vec<AgentState>,
}

impl RandomSearch {
    /// Random search over `config`'s agents in action mode `mode`, seeded by `seed`.
    pub fn new(
        config: &Config,
        mode: ActionMode,
        settings: RandomSearchSettings,
        seed: u64,
    ) -> Result<RandomSearch> {
        let [low, high] = settings.hold_steps;
        if !(1 <= low && low <= high && high <= MAX_HOLD_STEPS) {
            return Err(CoreError::config(
                "hold_steps",
                format!("{:?}", settings.hold_steps),
                format!("two ints with 1 <= low <= high <= {MAX_HOLD_STEPS}"),
            ));
        }
        if !(1..=MAX_ATTEMPTS).contains(&settings.attempts) {
            return Err(CoreError::config(
                "attempts",
                settings.attempts,
                format!("an int in [1, {MAX_ATTEMPTS}]"),
            ));
        }
        if !(1..=CONTROL_PRIMITIVES.len()).contains(&settings.choices) {
            return Err(CoreError::config(
                "choices",
                settings.choices,
                format!("an int in [1, {}]", CONTROL_PRIMITIVES.len()),
            ));
        }
        let radius = config.wheelbase / config.phi_max.tan().max(1e-6);
        let lookahead = settings.lookahead.unwrap_or(2.0 * radius);
        if !(lookahead.is_finite() && lookahead >= 0.0) {
            return Err(CoreError::config(
                "lookahead",
                lookahead,
                "None or a finite number >= 0 (m)",
            ));
        }
        let mut search = RandomSearch {
            codec: Codec::new(mode, config),
            settings,
            checker: settings.collision_aware.then(|| Checker::new(config)),
            lookahead,
            crawl: (0.1 * config.v_max).max(1e-3),
            dt: config.dt,
            v_min: config.v_min,
            v_max: config.v_max,
            phi_max: config.phi_max,
            agents: Vec::new(),
        };
        search.agents = (0..config.n_agents)
            .map(|i| AgentState {
                rng: stream_at(seed, STREAM + i as u64),
                current: None,
                remaining: 0,
            })
            .collect();
        search.reset(seed);
        Ok(search)
    }

    pub fn settings(&self) -> RandomSearchSettings {
        self.settings
    }

    /// The look-ahead in use, m.
    pub fn lookahead(&self) -> f64 {
        self.lookahead
    }

    /// A uniform random action of the action space.
    fn draw(codec: &Codec, choices: usize, rng: &mut ChaCha8Rng) -> Command {
        let action = match codec.mode() {
            ActionMode::Discrete => Action::Discrete(rng.random_range(0..choices)),
            ActionMode::Control | ActionMode::Hybrid => {
                let speed = rng.random_range(-1.0..1.0f64) as f32;
                let steer = rng.random_range(-1.0..1.0f64) as f32;
                Action::Continuous([speed, steer])
            }
        };
        codec.command(action)
    }

    /// Whole steps the look-ahead adds to an arc of `control`.
    fn lookahead_steps(&self, control: Control) -> usize {
        let speed = control.v.abs(); // reversing cars look behind them as far
        if speed <= 1e-9 {
            return 0; // a standing car needs none
        }
        // saturating cast: a huge look-ahead is cut where the arc repeats
        (self.lookahead / speed.max(self.crawl) / self.dt).ceil() as usize
    }

    /// A new (command, hold) for agent `agent` at `pose` (see the module docs).
    fn decide(&mut self, agent: usize, pose: Pose) -> (Command, usize) {
        let [low, high] = self.settings.hold_steps;
        let choices = self.settings.choices;
        let state = &mut self.agents[agent];
        let draw = |rng: &mut ChaCha8Rng| {
            let command = Self::draw(&self.codec, choices, rng);
            (command, low + rng.random_range(0..=high - low))
        };
        if self.checker.is_none() {
            return draw(&mut state.rng);
        }
        let draws: Vec<(Command, usize)> = (0..self.settings.attempts)
            .map(|_| draw(&mut state.rng))
            .collect();
        let extras: Vec<usize> = draws
            .iter()
            .map(|(c, _)| self.lookahead_steps(c.control))
            .collect();
        let checker = self.checker.as_mut().expect("collision aware");
        for (&(command, hold), &extra) in draws.iter().zip(&extras) {
            let steps = hold.saturating_add(extra);
            if checker.is_safe(pose, command.control, steps, hold) {
                return (command, hold);
            }
        }
        let escape = |v: f64, phi: f64| (self.codec.encode(Control { v, phi }), low);
        let escapes = [self.phi_max, -self.phi_max, 0.0].map(|phi| escape(self.v_max, phi));
        let reverse = [self.phi_max, -self.phi_max, 0.0].map(|phi| escape(self.v_min, phi));
        let reverse = &reverse[..if self.v_min < 0.0 { 3 } else { 0 }];
        let candidates: Vec<(Command, usize)> = draws
            .into_iter()
            .chain(escapes)
            .chain(reverse.iter().copied())
            .collect();
        for &(command, hold) in &candidates {
            if checker.is_safe(pose, command.control, hold, hold) {
                return (command, hold);
            }
        }
        let mut best: Option<(Command, usize)> = None;
        for &(command, hold) in &candidates {
            if command.control.v.abs() <= 1e-9 {
                continue; // standing is step 4
            }
            let free = checker.free_steps(pose, command.control, hold);
            if free >= 1 && best.is_none_or(|(_, b)| free > b) {
                best = Some((command, free));
            }
        }
        best.unwrap_or_else(|| {
            let stop = self.codec.encode(Control {
                v: self.v_min.max(0.0),
                phi: 0.0,
            });
            (stop, 1)
        })
    }

    /// The per-agent state (random streams and holds) as bytes.
    pub fn state_bytes(&self) -> Vec<u8> {
        write_state(&self.agents)
    }

    /// Reads back [`RandomSearch::state_bytes`] of a controller built the same
    /// way; untrusted bytes that do not fit it are refused, leaving it unchanged.
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let mut agents: Vec<AgentState> = read_state(bytes)?;
        let bad = |what: String| Err(CoreError::Serialization(what));
        if agents.len() != self.agents.len() {
            return bad(format!(
                "random search state for {} agents, the controller has {}",
                agents.len(),
                self.agents.len()
            ));
        }
        for (i, a) in agents.iter_mut().enumerate() {
            if a.remaining > self.settings.hold_steps[1] {
                return bad(format!(
                    "agent {i} holds for {} more steps, above hold_steps {:?}",
                    a.remaining, self.settings.hold_steps
                ));
            }
            if let Some(command) = &mut a.current {
                let fits = match (command.action, self.codec.mode()) {
                    (Action::Discrete(k), ActionMode::Discrete) => k < self.settings.choices,
                    (Action::Continuous(v), ActionMode::Control | ActionMode::Hybrid) => {
                        v.iter().all(|x| x.abs() <= 1.0)
                    }
                    _ => false,
                };
                if !fits {
                    return bad(format!(
                        "agent {i} holds {:?}, not an action of this controller",
                        command.action
                    ));
                }
                // the control is what the action drives, never what the bytes say
                *command = self.codec.command(command.action);
            }
        }
        self.agents = agents;
        Ok(())
    }
}

impl Controller for RandomSearch {
    fn n_agents(&self) -> usize {
        self.agents.len()
    }

    fn checker_mut(&mut self) -> Option<&mut Checker> {
        self.checker.as_mut()
    }

    fn reset(&mut self, seed: u64) {
        for (i, a) in self.agents.iter_mut().enumerate() {
            a.rng = stream_at(seed, STREAM + i as u64);
        }
        self.restart();
    }

    fn restart(&mut self) {
        for a in &mut self.agents {
            a.current = None;
            a.remaining = 0;
        }
    }

    fn command(&mut self, agent: usize, view: &OwnView) -> Result<Command> {
        check_agent(agent, self.agents.len())?;
        let state = &self.agents[agent];
        let command = match state.current {
            Some(command) if state.remaining > 0 => command,
            _ => {
                let (command, hold) = self.decide(agent, view.pose);
                let state = &mut self.agents[agent];
                state.current = Some(command);
                state.remaining = hold;
                command
            }
        };
        self.agents[agent].remaining -= 1;
        Ok(command)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Obstacle;
    use crate::sim::Simulator;

    fn view(pose: Pose) -> OwnView<'static> {
        OwnView { pose, eta: &[] }
    }

    fn aware(config: &Config, mode: ActionMode, seed: u64) -> RandomSearch {
        RandomSearch::new(config, mode, RandomSearchSettings::default(), seed).unwrap()
    }

    #[test]
    fn holds_are_uniform_in_the_range_without_checks() {
        let config = Config::default();
        let settings = RandomSearchSettings {
            collision_aware: false,
            ..RandomSearchSettings::default()
        };
        let mut search = RandomSearch::new(&config, ActionMode::Control, settings, 1).unwrap();
        let (mut runs, mut last, mut run) = (Vec::new(), None, 0);
        for _ in 0..4000 {
            let c = search.command(0, &view(Pose::new(1.0, 1.0, 0.0))).unwrap();
            if Some(c) == last {
                run += 1;
            } else {
                if last.is_some() {
                    runs.push(run);
                }
                (last, run) = (Some(c), 1);
            }
        }
        assert!(runs.iter().all(|r| (2..=20).contains(r)), "{runs:?}");
        assert_eq!(*runs.iter().min().unwrap(), 2);
        assert_eq!(*runs.iter().max().unwrap(), 20);
    }

    #[test]
    fn the_chosen_arc_is_free_and_ends_live_facing_a_wall() {
        // 6 m from the east wall, facing it: most draws run into it.
        let config = Config::default();
        let pose = Pose::new(144.0, 50.0, 0.0);
        let mut checker = Checker::new(&config);
        assert!(checker.is_live(pose));
        for seed in 0..200 {
            for mode in [ActionMode::Hybrid, ActionMode::Discrete] {
                let mut search = aware(&config, mode, seed);
                let command = search.command(0, &view(pose)).unwrap();
                let hold = search.agents[0].remaining + 1;
                assert!((1..=20).contains(&hold));
                assert!(checker.is_free(pose, command.control, hold), "seed {seed}");
                let end = checker.end(pose, command.control, hold);
                assert!(checker.is_live(end), "seed {seed}: {command:?} x {hold}");
            }
        }
    }

    #[test]
    fn from_a_live_pose_one_attempt_always_finds_a_safe_arc() {
        // 5 m from the east wall, facing it: with one attempt and the
        // look-ahead the draw mostly fails; then the escapes decide.
        let config = Config::default();
        let settings = RandomSearchSettings {
            attempts: 1,
            ..RandomSearchSettings::default()
        };
        let mut checker = Checker::new(&config);
        let pose = Pose::new(145.0, 50.0, 0.0);
        assert!(checker.is_live(pose));
        let mut escapes = 0;
        for seed in 0..200 {
            let mut search =
                RandomSearch::new(&config, ActionMode::Control, settings, seed).unwrap();
            let command = search.command(0, &view(pose)).unwrap();
            let hold = search.agents[0].remaining + 1;
            assert!(checker.is_free(pose, command.control, hold), "seed {seed}");
            assert!(checker.is_live(checker.end(pose, command.control, hold)));
            escapes += usize::from(command.action == Action::Continuous([1.0, 1.0]));
        }
        assert!(escapes > 10, "{escapes}");
    }

    #[test]
    fn a_pinned_car_stands_instead_of_pressing_into_the_wall() {
        let config = Config::default();
        let pinned = Pose::new(150.0, 50.0, 0.0);
        for mode in [ActionMode::Control, ActionMode::Discrete] {
            let mut search = aware(&config, mode, 3);
            let command = search.command(0, &view(pinned)).unwrap();
            assert_eq!(command.control, Control { v: 0.0, phi: 0.0 });
            assert_eq!(search.agents[0].remaining, 0, "decides again next step");
        }
        // Along the wall, too close to circle, but free ahead: it drives on.
        let along = Pose::new(149.95, 50.0, std::f64::consts::FRAC_PI_2);
        let mut checker = Checker::new(&config);
        assert!(!checker.is_live(along));
        for seed in 0..20 {
            let mut search = aware(&config, ActionMode::Control, seed);
            let command = search.command(0, &view(along)).unwrap();
            assert!(command.control.v > 0.0, "seed {seed}");
            assert!(checker.is_free(along, command.control, 1), "seed {seed}");
        }
    }

    #[test]
    fn many_episodes_never_pin_an_agent() {
        for preset in ["default", "obstacles"] {
            let config = Config {
                n_agents: 10,
                max_steps: 300,
                ..Config::preset(preset).unwrap()
            };
            let mut sim = Simulator::new(config.clone()).unwrap();
            let mut search = aware(&config, ActionMode::Hybrid, 0);
            let mut hits = 0;
            for seed in 0..6 {
                sim.reset(seed).unwrap();
                search.reset(seed);
                while !sim.is_done() {
                    let controls = search.controls(&sim).unwrap();
                    hits += sim
                        .step(&controls)
                        .unwrap()
                        .obstacle_collisions
                        .iter()
                        .sum::<u32>();
                }
            }
            assert_eq!(hits, 0, "{preset}");
        }
    }

    #[test]
    fn same_seed_same_draws_and_agents_have_their_own_streams() {
        let config = Config::default();
        let run = |seed: u64, agent: usize| {
            let mut search = aware(&config, ActionMode::Hybrid, seed);
            (0..50)
                .map(|_| {
                    search
                        .command(agent, &view(Pose::new(75.0, 50.0, 0.3)))
                        .unwrap()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(4, 0), run(4, 0));
        assert_ne!(run(4, 0), run(5, 0));
        assert_ne!(run(4, 0), run(4, 1));
        // reset(seed) is a fresh controller of that seed
        let mut search = aware(&config, ActionMode::Hybrid, 9);
        search
            .command(0, &view(Pose::new(75.0, 50.0, 0.3)))
            .unwrap();
        search.reset(4);
        let again: Vec<_> = (0..50)
            .map(|_| {
                search
                    .command(0, &view(Pose::new(75.0, 50.0, 0.3)))
                    .unwrap()
            })
            .collect();
        assert_eq!(again, run(4, 0));
    }

    #[test]
    fn obstacles_are_avoided_like_walls() {
        let config = Config {
            obstacles: vec![Obstacle::rect([80.0, 40.0], [90.0, 60.0])],
            ..Config::default()
        };
        let pose = Pose::new(74.0, 50.0, 0.0);
        let mut checker = Checker::new(&config);
        for seed in 0..100 {
            let mut search = aware(&config, ActionMode::Control, seed);
            let command = search.command(0, &view(pose)).unwrap();
            let hold = search.agents[0].remaining + 1;
            assert!(checker.is_free(pose, command.control, hold), "seed {seed}");
            assert!(checker.is_live(checker.end(pose, command.control, hold)));
        }
    }

    #[test]
    fn bad_settings_and_states_are_refused() {
        let config = Config::default();
        for settings in [
            RandomSearchSettings {
                hold_steps: [0, 3],
                ..Default::default()
            },
            RandomSearchSettings {
                hold_steps: [5, 2],
                ..Default::default()
            },
            RandomSearchSettings {
                attempts: 0,
                ..Default::default()
            },
            RandomSearchSettings {
                lookahead: Some(f64::NAN),
                ..Default::default()
            },
            RandomSearchSettings {
                lookahead: Some(-1.0),
                ..Default::default()
            },
            RandomSearchSettings {
                choices: 12,
                ..Default::default()
            },
        ] {
            assert!(RandomSearch::new(&config, ActionMode::Control, settings, 0).is_err());
        }
        let mut search = aware(&config, ActionMode::Control, 0);
        search
            .command(2, &view(Pose::new(75.0, 50.0, 0.0)))
            .unwrap();
        let bytes = search.state_bytes();
        let mut copy = aware(&config, ActionMode::Control, 1);
        copy.load_state(&bytes).unwrap();
        assert_eq!(copy.agents, search.agents);
        let mut discrete = aware(&config, ActionMode::Discrete, 0);
        assert!(discrete.load_state(&bytes).is_err());
        assert!(copy.load_state(&bytes[..bytes.len() - 3]).is_err());
        assert!(copy.command(6, &view(Pose::new(75.0, 50.0, 0.0))).is_err());
    }
}
