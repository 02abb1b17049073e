//! Scripted controllers: the reference policies random search, lawnmower and
//! greedy, run in the core beside the IDC planner.
//!
//! A controller decides one agent at a time from what that agent observes of
//! itself ([`OwnView`]: its own pose and its own map `U_i`, exactly as its
//! observation encodes them, float32 rounding included), never from other
//! agents' state. It returns a [`Command`]: the action in the env's action
//! space and the control `(v, phi)` that action drives once the env decodes it
//! ([`Codec`]), so every check is made on what will really be driven.
//!
//! The collision checks are the core's own ([`Checker`]): held controls are
//! stepped with the environment's arcs and checked with the planner's edge
//! check ([`Rrt::edge_is_free`]), and a pose is *live* when the car can circle
//! there at full lock without touching anything (the same circle forwards or
//! backwards). Without reverse (`v_min >= 0`, the default) a car that stops
//! facing a wall closer than it can turn away from stays there for the rest
//! of the episode, so all three controllers only ever step from live pose to
//! live pose when they can; with `v_min < 0` they also try reverse controls
//! when no forward one is safe, and so back such a car out.
//!
//! Each controller is driven by [`Controller::command`] (one agent, from its
//! view) or [`Controller::controls`] (all agents of a [`Simulator`], their views
//! built as their observations would give them), and [`Controller::reset`]
//! reseeds it. Whatever is random comes from one ChaCha stream per agent,
//! derived from the controller's seed alone.

pub mod greedy;
pub mod lawnmower;
pub mod random_search;

use serde::{Deserialize, Serialize};

use crate::action::{ActionDecoder, ActionMode, CONTROL_PRIMITIVES};
use crate::config::Config;
use crate::dynamics::{turning_radius, Arc, Control, Pose};
use crate::error::{CoreError, Result};
use crate::geometry::Vec2;
use crate::observation::POSE_LEN;
use crate::planner::{Car, Rrt, RrtSettings};
use crate::sim::{AgentAction, Simulator};
use crate::world::World;

pub use greedy::{Greedy, GreedySettings};
pub use lawnmower::{Lawnmower, LawnmowerSettings, Orientation};
pub use random_search::{RandomSearch, RandomSearchSettings};

/// Clearance, m, that the quick proof of a free turning circle asks for beyond
/// the radius: above the planner's edge margin, so that the quick and the
/// exact check agree on what "free" means.
const LIVE_MARGIN: f64 = 0.15;

/// The planner's edge margin (`NEAR` in `planner/rrt.rs`): a turning circle
/// that comes closer to a wall never passes its edge check.
const EDGE_MARGIN: f64 = 0.1;

/// Longest exact check of a turning circle, in steps (one turn of a very slow
/// car): past it a circle that the quick proof did not clear counts as blocked.
const MAX_CIRCLE_STEPS: usize = 4096;

/// An action in the env's action space.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Action {
    /// `"control"` / `"hybrid"`: speed and steering in `[-1, 1]`, as float32
    /// (in `"hybrid"` mode the env's array adds `-1`: never the planner).
    Continuous([f32; 2]),
    /// `"discrete"`: an index of [`CONTROL_PRIMITIVES`] (never the planner).
    Discrete(usize),
}

/// What a controller decided for one agent: the action and the control it drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub action: Action,
    pub control: Control,
}

/// Physical controls to actions of one action mode and back, with the env's
/// own decoder, so that [`Command::control`] is what the env will drive.
#[derive(Debug, Clone)]
pub struct Codec {
    mode: ActionMode,
    decoder: ActionDecoder,
    v_min: f64,
    v_max: f64,
    phi_max: f64,
    /// The primitives' controls, as the env decodes them.
    primitives: Vec<Control>,
}

impl Codec {
    pub fn new(mode: ActionMode, config: &Config) -> Codec {
        let decoder = ActionDecoder::new(mode, true, config.v_min, config.v_max, config.phi_max);
        let primitives = (0..CONTROL_PRIMITIVES.len())
            .map(|k| match decoder.decode_discrete(k as i64) {
                Ok(AgentAction::Control(c)) => c,
                // Unreachable: every index below the planner's is a primitive.
                _ => Control::default(),
            })
            .collect();
        Codec {
            mode,
            decoder,
            v_min: config.v_min,
            v_max: config.v_max,
            phi_max: config.phi_max,
            primitives,
        }
    }

    pub fn mode(&self) -> ActionMode {
        self.mode
    }

    /// The primitives' controls, index by index.
    pub fn primitives(&self) -> &[Control] {
        &self.primitives
    }

    /// The control the env drives for `action`.
    pub fn decode(&self, action: Action) -> Control {
        let decoded = match action {
            Action::Continuous([speed, steer]) => self
                .decoder
                .decode_continuous(&[speed as f64, steer as f64, -1.0][..self.mode.width().max(2)]),
            Action::Discrete(k) => self.decoder.decode_discrete(k as i64),
        };
        match decoded {
            Ok(AgentAction::Control(c)) => c,
            // Unreachable for the actions encode makes (finite, in range, never
            // the planner); the slowest straight control is the harmless answer.
            _ => Control {
                v: self.v_min,
                phi: 0.0,
            },
        }
    }

    /// The action nearest `control` (in discrete mode the nearest primitive,
    /// in speed / `v_max` and steering / `phi_max`), with what it drives.
    pub fn encode(&self, control: Control) -> Command {
        let action = match self.mode {
            ActionMode::Discrete => Action::Discrete(self.nearest_primitive(control)),
            ActionMode::Control | ActionMode::Hybrid => {
                let half = (self.v_max - self.v_min) / 2.0;
                let speed = if half > 0.0 {
                    (control.v - (self.v_max + self.v_min) / 2.0) / half
                } else {
                    0.0
                };
                let steer = if self.phi_max > 0.0 {
                    control.phi / self.phi_max
                } else {
                    0.0
                };
                let unit = |a: f64| if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) } as f32;
                Action::Continuous([unit(speed), unit(steer)])
            }
        };
        self.command(action)
    }

    /// `action` with the control it drives.
    pub fn command(&self, action: Action) -> Command {
        Command {
            action,
            control: self.decode(action),
        }
    }

    /// The primitive nearest `control` (the first on ties).
    pub fn nearest_primitive(&self, control: Control) -> usize {
        let scale = (self.v_max.max(1e-9), self.phi_max.max(1e-9));
        let gap = |p: &Control| {
            let (dv, dp) = ((control.v - p.v) / scale.0, (control.phi - p.phi) / scale.1);
            dv * dv + dp * dp
        };
        let mut best = (f64::INFINITY, 0);
        for (k, p) in self.primitives.iter().enumerate() {
            let g = gap(p);
            if g < best.0 {
                best = (g, k);
            }
        }
        best.1
    }
}

/// The length of one agent's observation under `config` (SPEC section 7).
pub fn obs_dim(config: &Config) -> usize {
    crate::observation::obs_dim_of(config)
}

/// What an agent knows of itself: its pose and its own map, as its
/// observation gives them.
#[derive(Debug, Clone, Copy)]
pub struct OwnView<'a> {
    /// From the `own_pose` part: any input gives a finite pose in the area.
    pub pose: Pose,
    /// The `own_map` part (`eta` per cell, row-major from the bottom-left
    /// cell), or empty when the controller needs no map.
    pub eta: &'a [f32],
}

impl<'a> OwnView<'a> {
    /// The view of one observation vector (`obs_dim(config)` numbers).
    pub fn from_observation(observation: &'a [f32], config: &Config) -> Result<OwnView<'a>> {
        let dim = obs_dim(config);
        if observation.len() != dim {
            return Err(CoreError::InvalidAction(format!(
                "an observation has {} numbers; expected {dim} (obs_dim of this config)",
                observation.len()
            )));
        }
        Ok(OwnView {
            pose: decode_pose(&observation[..POSE_LEN], config),
            eta: &observation[POSE_LEN..POSE_LEN + config.n_cells()],
        })
    }
}

/// The pose an `own_pose` part describes (`x / W`, `y / H`, `cos`, `sin`, ...).
/// NaN reads as 0 and infinities as +-1, positions are clipped into the area:
/// a controller never fails on a strange observation.
pub fn decode_pose(own_pose: &[f32], config: &Config) -> Pose {
    let read = |k: usize| {
        let v = own_pose.get(k).copied().unwrap_or(0.0);
        if v.is_nan() {
            0.0
        } else if v.is_infinite() {
            v.signum() as f64
        } else {
            v as f64
        }
    };
    let x = read(0).clamp(0.0, 1.0) * config.width;
    let y = read(1).clamp(0.0, 1.0) * config.height;
    Pose::new(x, y, read(3).atan2(read(2)))
}

/// Agent `agent`'s pose as its observation gives it: its true pose through the
/// observation's float32 encoding ([`decode_pose`] of `own_pose`).
pub fn observed_pose(sim: &Simulator, agent: usize) -> Pose {
    let c = sim.config();
    let pose = sim.poses()[agent];
    let own = [
        (pose.x / c.width).clamp(0.0, 1.0) as f32,
        (pose.y / c.height).clamp(0.0, 1.0) as f32,
        pose.theta.cos() as f32,
        pose.theta.sin() as f32,
    ];
    decode_pose(&own, c)
}

/// Agent `agent`'s own map as its observation gives it (float32 `eta` per cell).
pub fn observed_eta(sim: &Simulator, agent: usize, out: &mut Vec<f32>) {
    let (t, table) = (sim.time(), sim.eta_table());
    out.clear();
    out.extend(
        sim.agent_map(agent)
            .last_scan
            .iter()
            .map(|&last| table.eta(t, last) as f32),
    );
}

/// A map entry as a weight in `[0, 1]` (NaN counts as 0).
pub(crate) fn eta_weight(e: f32) -> f64 {
    if e.is_nan() {
        0.0
    } else {
        (e as f64).clamp(0.0, 1.0)
    }
}

/// The collision checks of the scripted controllers: the environment's arcs,
/// the planner's edge check and free turning circles.
#[derive(Debug, Clone)]
pub struct Checker {
    world: World,
    car: Car,
    /// Full-lock turning radius, m (infinite without steering).
    radius: f64,
    /// Steps of one full-lock turn at top speed, plus one (the exact check of a
    /// circle); `None` when no circle fits the area or the turn is too slow.
    circle_steps: Option<usize>,
    /// The settings of the planner's edge check (only the car's matter).
    rrt_settings: RrtSettings,
    /// The states of the arc being checked.
    states: Vec<Pose>,
}

impl Checker {
    pub fn new(config: &Config) -> Checker {
        let car = Car::from_config(config);
        let radius = turning_radius(config.phi_max, config.wheelbase);
        let fits = 2.0 * (radius + LIVE_MARGIN) <= config.width.min(config.height);
        let steps = (std::f64::consts::TAU * radius / config.v_max / config.dt).ceil() + 1.0;
        let circle_steps = (fits && steps <= MAX_CIRCLE_STEPS as f64).then_some(steps as usize);
        Checker {
            world: World::new(config.width, config.height, config.obstacles.clone()),
            car,
            radius,
            circle_steps,
            rrt_settings: RrtSettings {
                control_samples: 1,
                duration_steps: [1, 1],
                heading_weight: car.heading_weight(),
            },
            states: Vec::new(),
        }
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Checks against `obstacles` from now on (an episode's own layout, see
    /// `Simulator::world`); the same obstacles change nothing.
    pub fn set_obstacles(&mut self, obstacles: &[crate::geometry::Obstacle]) {
        if self.world.obstacles != obstacles {
            self.world = World::new(self.world.width, self.world.height, obstacles.to_vec());
        }
    }

    pub fn car(&self) -> Car {
        self.car
    }

    /// Full-lock turning radius, m.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The states after each of `steps` steps of `control` from `start`,
    /// computed as the environment steps them.
    pub fn states(&mut self, start: Pose, control: Control, steps: usize) -> &[Pose] {
        self.fill_states(start, control, steps);
        &self.states
    }

    fn fill_states(&mut self, start: Pose, control: Control, steps: usize) {
        let (dt, wheelbase) = (self.car.dt, self.car.wheelbase);
        self.states.clear();
        let mut state = start;
        for _ in 0..steps {
            state = Arc::new(state, control, wheelbase).at(dt);
            self.states.push(state);
        }
    }

    /// The pose after `steps` steps of `control` from `start`.
    pub fn end(&self, start: Pose, control: Control, steps: usize) -> Pose {
        let mut state = start;
        for _ in 0..steps {
            state = Arc::new(state, control, self.car.wheelbase).at(self.car.dt);
        }
        state
    }

    fn rrt(&self) -> Rrt<'_> {
        Rrt::new(&self.world, self.car, self.rrt_settings)
    }

    /// True when holding `control` for `steps` steps from `start` is free:
    /// the environment would never stop it, and it keeps the planner's margin
    /// from walls and obstacles (see [`Rrt::edge_is_free`]).
    pub fn is_free(&mut self, start: Pose, control: Control, steps: usize) -> bool {
        let steps = steps.min(self.repeat_steps(control));
        self.fill_states(start, control, steps);
        self.rrt().edge_is_free(start, control, &self.states)
    }

    /// The most whole steps (up to `steps`) that holding `control` from
    /// `start` stays free.
    pub fn free_steps(&mut self, start: Pose, control: Control, steps: usize) -> usize {
        let checked = steps.min(self.repeat_steps(control));
        self.fill_states(start, control, checked);
        let rrt = self.rrt();
        if rrt.edge_is_free(start, control, &self.states) {
            return steps;
        }
        // The longest free prefix, by bisection (a prefix of a free edge is free).
        let (mut free, mut blocked) = (0, checked);
        while blocked - free > 1 {
            let mid = (free + blocked) / 2;
            if rrt.edge_is_free(start, control, &self.states[..mid]) {
                free = mid;
            } else {
                blocked = mid;
            }
        }
        free
    }

    /// Steps after which an arc of `control` can only repeat itself or has left
    /// the area: one full turn plus a step, or (wider arcs and straight lines)
    /// four diagonals of the area. Checking more proves nothing new.
    fn repeat_steps(&self, control: Control) -> usize {
        let speed = control.v.abs();
        if speed * self.car.dt <= 0.0 {
            return 1;
        }
        let period = Arc::new(Pose::new(0.0, 0.0, 0.0), control, self.car.wheelbase).turn_period();
        let diagonal = self.world.width.hypot(self.world.height);
        let time = period.min(4.0 * diagonal / speed);
        ((time / self.car.dt).ceil() + 1.0).min(usize::MAX as f64 / 2.0) as usize
    }

    /// The centre of the full-lock turning circle to `side` (+1 left, -1 right).
    pub fn turn_centre(&self, pose: Pose, side: f64) -> Vec2 {
        let (sin, cos) = pose.theta.sin_cos();
        self.centre_of(pose, sin, cos, side)
    }

    fn centre_of(&self, pose: Pose, sin: f64, cos: f64, side: f64) -> Vec2 {
        pose.position() + side * self.radius * Vec2::new(-sin, cos)
    }

    /// True when the car can circle at full lock from `pose` (to the left or
    /// to the right) without ever touching a wall or an obstacle: from a live
    /// pose the car can always go on, and driving that circle keeps it live.
    pub fn is_live(&mut self, pose: Pose) -> bool {
        let (sin, cos) = pose.theta.sin_cos();
        self.is_live_heading(pose, sin, cos)
    }

    /// [`Checker::is_live`] given the sine and cosine of the pose's heading.
    pub fn is_live_heading(&mut self, pose: Pose, sin: f64, cos: f64) -> bool {
        self.circle_is_free(pose, sin, cos, 1.0) || self.circle_is_free(pose, sin, cos, -1.0)
    }

    fn circle_is_free(&mut self, pose: Pose, sin: f64, cos: f64, side: f64) -> bool {
        if !self.radius.is_finite() {
            return false;
        }
        // Quick proof: nothing within radius + margin of the centre.
        let centre = self.centre_of(pose, sin, cos, side);
        if self.world.clearance(centre) >= self.radius + LIVE_MARGIN {
            return true;
        }
        // Quick refusal: the circle passes within the edge check's margin of
        // a wall (a full turn comes back to where it started, so even a start
        // against the wall is refused by the exact check).
        let world = &self.world;
        let walls = centre
            .x
            .min(world.width - centre.x)
            .min(centre.y)
            .min(world.height - centre.y);
        if walls < self.radius + EDGE_MARGIN {
            return false;
        }
        let Some(steps) = self.circle_steps else {
            return false;
        };
        let control = Control {
            v: self.car.v_max,
            phi: side * self.car.phi_max,
        };
        self.fill_states(pose, control, steps);
        self.rrt().edge_is_free(pose, control, &self.states)
    }

    /// The planner's edge check of `states`, the poses after each step of
    /// `control` from `start` (see [`Rrt::edge_is_free`]).
    pub fn edge_is_free(&self, start: Pose, control: Control, states: &[Pose]) -> bool {
        self.rrt().edge_is_free(start, control, states)
    }

    /// True when holding `control` from `start` stays free for `steps` steps
    /// and the pose after `end_step` steps is live.
    pub fn is_safe(
        &mut self,
        start: Pose,
        control: Control,
        steps: usize,
        end_step: usize,
    ) -> bool {
        let checked = steps.min(self.repeat_steps(control));
        self.fill_states(start, control, checked.max(end_step));
        if !self
            .rrt()
            .edge_is_free(start, control, &self.states[..checked])
        {
            return false;
        }
        let end = match end_step {
            0 => start,
            k => self.states[k - 1],
        };
        self.is_live(end)
    }

    /// How much room (m) the freer full-lock circle of `pose` keeps from walls
    /// and obstacles (a lower bound; negative when both touch something).
    pub fn circle_room(&self, pose: Pose) -> f64 {
        if !self.radius.is_finite() {
            return f64::NEG_INFINITY;
        }
        [1.0, -1.0]
            .into_iter()
            .map(|side| self.world.clearance(self.turn_centre(pose, side)) - self.radius)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Seconds (up to one step) that `control` drives from `start` before a
    /// wall or obstacle stops it.
    pub fn step_time(&self, start: Pose, control: Control) -> f64 {
        self.world
            .drive(start, control, self.car.dt, self.car.wheelbase)
            .time
    }
}

/// The choice among candidate commands when none is safe (higher is better):
/// a move whose step is free comes first, the roomier the circles of its end
/// pose the better (it may still escape); then standing still (a car that can
/// no longer avoid the wall waits instead of pressing into it for the rest of
/// the episode); then the moves that hit, the later the better.
pub(crate) fn fallback_rank(checker: &mut Checker, pose: Pose, control: Control) -> f64 {
    let moving = control.v.abs() > 1e-9; // forwards or, with v_min < 0, backwards
    if !moving {
        return 0.0;
    }
    if checker.is_free(pose, control, 1) {
        let end = checker.end(pose, control, 1);
        1e6 + checker.circle_room(end).max(-1e5)
    } else {
        checker.step_time(pose, control) - 1e3
    }
}

/// A seeded, deterministic scripted controller of every agent of one config.
pub trait Controller {
    /// Agents it controls (the config's `n_agents`).
    fn n_agents(&self) -> usize;

    /// Whether [`Controller::command`] reads the view's map.
    fn uses_map(&self) -> bool {
        false
    }

    /// Starts a new episode with the random streams of `seed`.
    fn reset(&mut self, seed: u64);

    /// The collision checker, when the controller has one.
    fn checker_mut(&mut self) -> Option<&mut Checker> {
        None
    }

    /// Makes the collision checks use `obstacles`, the episode's own (they
    /// differ from the config's with `clutter_count`). [`Controller::commands`]
    /// does it from the simulator; drivers that see only observations call it
    /// after each reset.
    fn set_obstacles(&mut self, obstacles: &[crate::geometry::Obstacle]) {
        if let Some(checker) = self.checker_mut() {
            checker.set_obstacles(obstacles);
        }
    }

    /// Starts a new episode, the random streams going on where they are.
    fn restart(&mut self);

    /// The episode's prior map (probability of a target per cell, see
    /// `Simulator::prior`), or `None` without hotspot clusters. Only the
    /// greedy controller uses it; [`Controller::commands`] sets it from the
    /// simulator, drivers that see only observations set it after each reset.
    fn set_prior(&mut self, _prior: Option<&[f64]>) {}

    /// The command of agent `agent`, seeing `view`. Call once per agent and step.
    fn command(&mut self, agent: usize, view: &OwnView) -> Result<Command>;

    /// The command of every agent of `sim`, each from its own view.
    fn commands(&mut self, sim: &Simulator) -> Result<Vec<Command>> {
        let n = sim.config().n_agents;
        if n != self.n_agents() {
            return Err(CoreError::InvalidAction(format!(
                "the controller drives {} agents, the simulator has {n}",
                self.n_agents()
            )));
        }
        self.set_obstacles(&sim.world().obstacles);
        self.set_prior(sim.has_prior().then(|| sim.prior()));
        let mut eta = Vec::new();
        (0..n)
            .map(|agent| {
                if self.uses_map() {
                    observed_eta(sim, agent, &mut eta);
                }
                let view = OwnView {
                    pose: observed_pose(sim, agent),
                    eta: &eta,
                };
                self.command(agent, &view)
            })
            .collect()
    }

    /// The controls of every agent of `sim`, for `Simulator::step`.
    fn controls(&mut self, sim: &Simulator) -> Result<Vec<Control>> {
        Ok(self.commands(sim)?.iter().map(|c| c.control).collect())
    }
}

/// Any scripted controller (for the bindings and for whole-episode rollouts).
#[derive(Debug, Clone)]
pub enum Scripted {
    RandomSearch(RandomSearch),
    Lawnmower(Lawnmower),
    Greedy(Greedy),
}

impl Scripted {
    /// The policy name: `"random"`, `"lawnmower"` or `"greedy"`.
    pub fn name(&self) -> &'static str {
        match self {
            Scripted::RandomSearch(_) => "random",
            Scripted::Lawnmower(_) => "lawnmower",
            Scripted::Greedy(_) => "greedy",
        }
    }

    fn inner(&self) -> &dyn Controller {
        match self {
            Scripted::RandomSearch(c) => c,
            Scripted::Lawnmower(c) => c,
            Scripted::Greedy(c) => c,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn Controller {
        match self {
            Scripted::RandomSearch(c) => c,
            Scripted::Lawnmower(c) => c,
            Scripted::Greedy(c) => c,
        }
    }

    /// What changes while it drives (random streams, holds, legs), as bytes.
    pub fn state_bytes(&self) -> Vec<u8> {
        match self {
            Scripted::RandomSearch(c) => c.state_bytes(),
            Scripted::Lawnmower(c) => c.state_bytes(),
            Scripted::Greedy(_) => write_state(&()),
        }
    }

    /// Reads back [`Scripted::state_bytes`] of a controller built the same
    /// way; bytes that do not fit are refused and change nothing.
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        match self {
            Scripted::RandomSearch(c) => c.load_state(bytes),
            Scripted::Lawnmower(c) => c.load_state(bytes),
            Scripted::Greedy(_) => read_state::<()>(bytes),
        }
    }
}

impl Controller for Scripted {
    fn n_agents(&self) -> usize {
        self.inner().n_agents()
    }

    fn uses_map(&self) -> bool {
        self.inner().uses_map()
    }

    fn reset(&mut self, seed: u64) {
        self.inner_mut().reset(seed)
    }

    fn checker_mut(&mut self) -> Option<&mut Checker> {
        self.inner_mut().checker_mut()
    }

    fn set_prior(&mut self, prior: Option<&[f64]>) {
        self.inner_mut().set_prior(prior)
    }

    fn restart(&mut self) {
        self.inner_mut().restart()
    }

    fn command(&mut self, agent: usize, view: &OwnView) -> Result<Command> {
        self.inner_mut().command(agent, view)
    }
}

/// Checks an agent index against the number of agents.
pub(crate) fn check_agent(agent: usize, n: usize) -> Result<()> {
    if agent < n {
        Ok(())
    } else {
        Err(CoreError::InvalidAction(format!(
            "agent index {agent} outside [0, {n})"
        )))
    }
}

/// Reads a controller's state back from bytes (postcard), refusing garbage.
pub(crate) fn read_state<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T> {
    postcard::from_bytes(bytes).map_err(|e| CoreError::Serialization(e.to_string()))
}

pub(crate) fn write_state<T: Serialize>(state: &T) -> Vec<u8> {
    postcard::to_allocvec(state).expect("controller states always serialise")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation;

    fn stepped_sim(config: Config, steps: usize) -> Simulator {
        let mut sim = Simulator::new(config).unwrap();
        sim.reset(3).unwrap();
        let mut rng = crate::rng::stream(3, crate::rng::Stream::Controls);
        for _ in 0..steps {
            let controls = sim.random_controls(&mut rng);
            sim.step(&controls).unwrap();
        }
        sim
    }

    #[test]
    fn views_from_the_simulator_are_those_of_the_observations() {
        let config = Config::preset("obstacles").unwrap();
        let sim = stepped_sim(config.clone(), 7);
        let all = observation::observations(&sim);
        let dim = observation::obs_dim(&sim);
        assert_eq!(dim, obs_dim(&config));
        let mut eta = Vec::new();
        for agent in 0..config.n_agents {
            let row = &all[agent * dim..(agent + 1) * dim];
            let view = OwnView::from_observation(row, &config).unwrap();
            assert_eq!(view.pose, observed_pose(&sim, agent));
            observed_eta(&sim, agent, &mut eta);
            assert_eq!(view.eta, &eta[..]);
            let truth = sim.poses()[agent];
            assert!((view.pose.x - truth.x).abs() < 1e-4 && (view.pose.y - truth.y).abs() < 1e-4);
        }
    }

    #[test]
    fn strange_observations_give_finite_poses_in_the_area() {
        let config = Config::default();
        for own in [
            [f32::NAN; 4],
            [f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, 0.0],
            [0.0; 4],
            [7.0, -3.0, -2.0, 5.0],
        ] {
            let p = decode_pose(&own, &config);
            assert!(
                p.x.is_finite() && p.y.is_finite() && p.theta.is_finite(),
                "{own:?}"
            );
            assert!((0.0..=150.0).contains(&p.x) && (0.0..=100.0).contains(&p.y));
        }
        let short = [0.5f32; 3];
        assert!(OwnView::from_observation(&short, &config).is_err());
    }

    #[test]
    fn encoded_actions_decode_to_what_the_env_drives() {
        let config = Config {
            v_min: 0.7,
            ..Config::default()
        };
        for mode in [
            ActionMode::Hybrid,
            ActionMode::Control,
            ActionMode::Discrete,
        ] {
            let codec = Codec::new(mode, &config);
            let decoder = ActionDecoder::new(mode, false, 0.7, 5.0, 0.6);
            for control in [
                Control { v: 5.0, phi: 0.6 },
                Control { v: 0.7, phi: -0.6 },
                Control { v: 3.3, phi: 0.1 },
                Control {
                    v: f64::NAN,
                    phi: 9.0,
                },
            ] {
                let command = codec.encode(control);
                let expected = match command.action {
                    Action::Continuous([a, b]) => {
                        let values = [a as f64, b as f64, -1.0];
                        decoder.decode_continuous(&values[..mode.width()])
                    }
                    Action::Discrete(k) => decoder.decode_discrete(k as i64),
                };
                assert_eq!(expected, Ok(AgentAction::Control(command.control)));
            }
        }
        let discrete = Codec::new(ActionMode::Discrete, &config);
        assert_eq!(
            discrete.encode(Control { v: 5.0, phi: 0.6 }).action,
            Action::Discrete(10)
        );
        assert_eq!(
            discrete.encode(Control { v: 0.0, phi: 0.0 }).action,
            Action::Discrete(0)
        );
    }

    #[test]
    fn the_turning_circle_holds_every_full_lock_state() {
        let config = Config::default();
        let mut checker = Checker::new(&config);
        let start = Pose::new(40.0, 30.0, 2.0);
        for side in [1.0, -1.0] {
            let centre = checker.turn_centre(start, side);
            let control = Control {
                v: 5.0,
                phi: side * config.phi_max,
            };
            let radius = checker.radius();
            for p in checker.states(start, control, 30) {
                assert!(((p.position() - centre).norm() - radius).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn a_pose_is_live_when_a_full_lock_circle_is_free() {
        let config = Config::default();
        let mut checker = Checker::new(&config);
        assert!(checker.is_live(Pose::new(75.0, 50.0, 0.0)));
        // Facing the east wall 1 m away: both circles reach into it.
        assert!(!checker.is_live(Pose::new(149.0, 50.0, 0.0)));
        // Along the wall: the circle away from it is free.
        assert!(checker.is_live(Pose::new(149.5, 50.0, std::f64::consts::FRAC_PI_2)));
        // Facing a corner: nothing.
        assert!(!checker.is_live(Pose::new(148.0, 98.0, 0.8)));
        // An obstacle in the middle of the left circle does not block it (the
        // quick proof fails, the exact check passes); one on its path does.
        let pose = Pose::new(75.0, 50.0, 0.0);
        for (centre, left_free) in [([75.0, 53.65], true), ([75.0, 57.3], false)] {
            let config = Config {
                obstacles: vec![crate::geometry::Obstacle::circle(centre, 1.0)],
                ..Config::default()
            };
            let mut checker = Checker::new(&config);
            assert!(checker.world().clearance(checker.turn_centre(pose, 1.0)) < checker.radius());
            assert_eq!(
                checker.circle_is_free(pose, 0.0, 1.0, 1.0),
                left_free,
                "{centre:?}"
            );
            assert!(checker.circle_is_free(pose, 0.0, 1.0, -1.0));
            assert!(checker.is_live(pose));
        }
    }

    #[test]
    fn driving_a_free_circle_keeps_the_pose_live() {
        let config = Config::default();
        let mut checker = Checker::new(&config);
        let mut pose = Pose::new(6.0, 50.0, std::f64::consts::FRAC_PI_2);
        let control = Control { v: 5.0, phi: -0.6 };
        assert!(checker.circle_is_free(pose, 1.0, 0.0, -1.0));
        for _ in 0..40 {
            pose = checker.end(pose, control, 1);
            assert!(checker.is_live(pose) && checker.is_free(pose, control, 1));
        }
    }

    #[test]
    fn free_steps_stop_before_the_wall() {
        let config = Config::default();
        let mut checker = Checker::new(&config);
        let toward = Pose::new(130.0, 50.0, 0.0);
        let straight = Control { v: 5.0, phi: 0.0 };
        // 2.5 m a step, 20 m to the wall, 0.1 m margin: 7 steps.
        assert_eq!(checker.free_steps(toward, straight, 20), 7);
        assert!(checker.is_free(toward, straight, 7));
        assert!(!checker.is_free(toward, straight, 8));
        assert_eq!(checker.free_steps(toward, straight, 5), 5);
        // Standing still is always free.
        assert!(checker.is_free(toward, Control { v: 0.0, phi: 0.0 }, 1_000_000));
    }
}
