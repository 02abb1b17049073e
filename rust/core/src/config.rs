//! The one config of the environment (SPEC sections 1-7). Defaults are the
//! paper's values where it gives one; every field is validated with a message
//! that names the field, the value and the allowed range.

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::geometry::Obstacle;

mod schema;

pub use schema::{allowed, schema, schema_json, Allowed, FieldSchema, FieldType, FIELDS};

/// What an agent's own map `U_i` learns from (SPEC section 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapSharing {
    /// Its own scans only (the paper).
    None,
    /// Also the footprints of the neighbours it perceives, at their estimated positions.
    Perceived,
    /// Perfect communication: every agent's map is the global map.
    Global,
}

/// Who gets which reward (SPEC section 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardMode {
    Individual,
    Team,
}

/// How an agent's normalised action is read (SPEC section 7; decoded by
/// [`crate::action::ActionDecoder`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// Speed, steering, and `> 0` to follow the IDC planner.
    Hybrid,
    /// Speed and steering.
    Control,
    /// An index into the control primitives, or the planner after them.
    Discrete,
}

impl ActionMode {
    pub const NAMES: [&'static str; 3] = ["hybrid", "control", "discrete"];

    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "hybrid" => Some(ActionMode::Hybrid),
            "control" => Some(ActionMode::Control),
            "discrete" => Some(ActionMode::Discrete),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ActionMode::Hybrid => "hybrid",
            ActionMode::Control => "control",
            ActionMode::Discrete => "discrete",
        }
    }

    /// Numbers per action: 3, 2, or 1 (the index).
    pub fn width(self) -> usize {
        match self {
            ActionMode::Hybrid => 3,
            ActionMode::Control => 2,
            ActionMode::Discrete => 1,
        }
    }
}

/// How start poses are chosen (SPEC section 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpawnMode {
    /// Seeded random free poses at least `spawn_spacing` apart.
    Random,
    /// Evenly spread along the bottom edge, facing into the area.
    Edge,
    /// The poses in `start_poses`.
    Explicit,
}

/// The IDC planner's interaction cost (SPEC section 8, step 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerCost {
    /// The paper's cost: the discrete Frechet distance to the nearest guessed
    /// neighbour trajectory (farther is better).
    Frechet,
    /// The paper's alternative: the area of the convex hull of the candidate
    /// and every guessed neighbour trajectory (larger is better).
    Hull,
    /// No interaction term: only the uncertainty the candidate would remove.
    Uncertainty,
}

/// Which IDC planner runs (SPEC section 8): ours or the paper's literal algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerVariant {
    /// The project's planner: every measured change of docs/planner.md on
    /// (candidates ranked by uncertainty rate, the rate as a score term,
    /// extreme root edges, live candidate ends, the separation term).
    Tuned,
    /// The paper's algorithm as written: `d` randomly selected root-to-leaf
    /// branches of a plain RRT, chosen by the Frechet (or hull) cost alone,
    /// guesses of `l` nodes; the choices the paper leaves open are listed in
    /// docs/planner.md.
    Paper,
}

/// How the planner's RRT samples configurations (SPEC section 8, step 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerSampling {
    /// A cell of the agent's map `U_i` drawn in proportion to its uncertainty,
    /// then a uniform point in it (the paper's importance sampling).
    Importance,
    /// A uniform point of the area.
    Uniform,
}

/// How an agent guesses a neighbour's trajectory (SPEC section 8, step 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeighborGuess {
    /// The paper's Guess Neighbour Strategy: a single-branch RRT from the
    /// neighbour's perceived state over the guesser's own map.
    Rrt,
    /// The neighbour keeps its perceived heading and speed, straight, stopping at walls.
    ConstantVelocity,
}

/// How targets move (SPEC section 11, the `moving` preset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetMotion {
    /// Targets stay where they were placed (the paper).
    Static,
    /// Each target drives straight at `target_speed`, its heading turned by
    /// a uniform draw in `[-target_turn, target_turn]` rad at every step.
    RandomWalk,
    /// Each target drives straight at `target_speed` to a random free
    /// waypoint, then to the next one.
    Waypoints,
}

/// Every parameter of the world, the agents, sensing, rewards and observations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub n_agents: usize,
    pub n_targets: usize,
    /// Area width in m (x extent).
    pub width: f64,
    /// Area height in m (y extent).
    pub height: f64,
    /// Uncertainty grid `(nx, ny)`.
    pub grid: [usize; 2],
    /// Step length in s.
    pub dt: f64,
    pub max_steps: usize,
    /// Speed range in m/s; `v_min < 0` (down to `-v_max`) lets the car reverse.
    pub v_min: f64,
    pub v_max: f64,
    /// Steering limit in rad.
    pub phi_max: f64,
    /// Wheelbase `L` in m.
    pub wheelbase: f64,
    /// Sensor radius `r` in m.
    pub sensor_radius: f64,
    /// Neighbour perception radius `R` in m; `None` means `sensor_radius`.
    pub neighbor_radius: Option<f64>,
    /// Standard deviation of perceived neighbour positions, m.
    pub sigma: f64,
    /// Standard deviation of perceived neighbour headings, rad.
    pub sigma_heading: f64,
    /// Standard deviation of perceived neighbour speeds, m/s.
    pub sigma_speed: f64,
    /// Agent centres closer than this are in contact, m.
    pub collision_distance: f64,
    /// Time constant of cell uncertainty, s.
    pub tau: f64,
    /// Time constant of target strength, s.
    pub tau_target: f64,
    /// Probability that a target within the sensor radius is detected at a scan.
    pub detection_probability: f64,
    pub map_sharing: MapSharing,
    pub reward_mode: RewardMode,
    /// Weight of the uncertainty-removed term.
    pub reward_uncertainty: f64,
    /// Weight of the target-strength-removed term.
    pub reward_target: f64,
    /// Penalty per agent-agent contact (subtracted).
    pub penalty_agent_collision: f64,
    /// Penalty per step that ran into a wall or obstacle (subtracted).
    pub penalty_obstacle_collision: f64,
    pub obstacles: Vec<Obstacle>,
    // --- scenario suite: `cluttered` (obstacles generated per episode, crate::layout) ---
    /// `[min, max]` obstacles generated for each episode besides `obstacles`,
    /// the count drawn uniformly (`[0, 0]`: none, the paper's world).
    pub clutter_count: [usize; 2],
    /// `[min, max]` size of a generated obstacle, m: a circle's diameter, a
    /// rectangle's longer side, the diameter of a polygon's circle.
    pub clutter_size: [f64; 2],
    /// Free gap, m, that generated obstacles keep from each other, from the
    /// config's obstacles, from the walls and from edge or explicit start
    /// positions; at least the car's turning diameter (see crate::layout).
    pub clutter_gap: f64,
    /// Weights of circles, rectangles and convex polygons among the generated obstacles.
    pub clutter_shapes: [f64; 3],
    /// Version of the generator: a version's layouts never change.
    pub clutter_version: usize,
    pub spawn: SpawnMode,
    /// Minimum distance between random start positions, m.
    pub spawn_spacing: f64,
    /// `[x, y, theta]` per agent, for `spawn = "explicit"`.
    pub start_poses: Vec<[f64; 3]>,
    /// Sensing and contact checks per step, evenly spaced in time along the arc.
    pub scan_substeps: usize,
    /// Neighbour slots in each observation.
    pub obs_neighbors: usize,
    /// Range-sensor rays in each observation (the `rays` part): ray `k`
    /// points `2 pi k / obs_rays` anticlockwise from the heading. 0 (the
    /// default): no such part, so the default layout is unchanged.
    pub obs_rays: usize,
    /// Range of each ray, m: the `rays` part holds `distance / obs_ray_range`,
    /// clipped to 1.
    pub obs_ray_range: f64,
    /// End the episode (termination) once every target has been detected.
    pub terminate_on_all_detected: bool,
    /// Resolution of `render_rgb`.
    pub pixels_per_meter: f64,
    /// Planner: `"tuned"` (ours, the default) or `"paper"` (the literal
    /// algorithm; it ignores the weights, `guess_nodes` and the tuned-only
    /// choices, and needs `planner_cost` `"frechet"` or `"hull"`).
    pub planner_variant: PlannerVariant,
    /// Planner: RRT nodes `l` grown from the agent's pose (root not counted).
    /// 20: in closed-loop episodes (docs/planner.md; 6 agents, 30 seeds) 10-20
    /// nodes gave `M'[eta]` 0.332-0.338 and almost no contacts, 30 gave 0.345
    /// and 40 0.357 with more contacts. Candidates average ~13 steps (6.5 s,
    /// up to 30 m), several replanning periods ahead; ~20 us per decision alone.
    pub planner_nodes: usize,
    /// Planner: candidate strategies `d` (root-to-leaf branches) scored per decision.
    /// 6: 3 was worse (`M'` 0.342, 1 contact per episode), 10 the same as 6
    /// within noise; the Frechet cost is `d * N_r` comparisons.
    pub planner_branches: usize,
    /// Planner: controls sampled per RRT extension (the free one ending
    /// nearest the sample is kept). 1: the paper's Extend-RRT (one control per
    /// new state), the cheapest, and no worse than 2 or 4 (0.339, 0.341).
    pub planner_control_samples: usize,
    /// Planner: `[min, max]` env steps an RRT edge holds its control.
    /// `[2, 4]` (1-2 s, up to 10 m at full speed): `[1, 4]` the same, `[2, 6]`
    /// worse (0.345, more contacts). Every plan is a whole number of steps, so
    /// the environment executes it exactly.
    pub planner_duration_steps: [usize; 2],
    /// Planner: interaction cost between a candidate and the guessed neighbour
    /// trajectories. `"frechet"`: the paper's cost (`"hull"` 0.341,
    /// `"uncertainty"` 0.344 against 0.336).
    pub planner_cost: PlannerCost,
    /// Planner: weight of `min_j Frechet(candidate, guess_j) / R`.
    /// 1: the paper's cost at its natural scale (one perception radius = 1);
    /// 0 gave 0.344, 3 the same `M'` with more contacts (0.5 per episode).
    pub planner_weight_frechet: f64,
    /// Planner: weight of `hull area / (width * height)` (with `planner_cost = "hull"`).
    /// 1: the paper's alternative at its natural scale (the whole area = 1).
    pub planner_weight_hull: f64,
    /// Planner: weight of the uncertainty a candidate would remove on `U_i`,
    /// as a fraction of the map per second of the branch (without neighbours
    /// this term alone decides, whatever its weight). 10: results were flat
    /// from 1 to 30; 10 puts a typical rate (~0.01 /s) at 0.1, a tie-breaker
    /// beside the Frechet term.
    pub planner_weight_uncertainty: f64,
    /// Planner: weight of `min(closest approach, R) / R`, the smallest distance
    /// between the candidate and a guessed neighbour trajectory at the same
    /// step (0 switches the term off: the paper has no such term). 10: without
    /// it agents met 2.9 times per episode (the paper reports 0.7 for IDC),
    /// with 5 0.27, with 10 0.07, and `M'` improved too (0.349 to 0.336).
    pub planner_weight_separation: f64,
    /// Planner: how the RRT samples configurations. `"importance"`: the
    /// paper's; uniform measured the same within noise (0.337).
    pub planner_sampling: PlannerSampling,
    /// Planner: env steps a plan is followed before replanning (sooner when it runs out).
    /// 2 (1 s): `M'` 0.336 against 0.366 at 4; replanning every step gains
    /// 0.006 for twice the planning time.
    pub replan_every: usize,
    /// Planner: how neighbours' trajectories are guessed. `"rrt"`: the
    /// paper's (`"constant_velocity"` the same `M'`, more contacts: 0.6).
    pub neighbor_guess: NeighborGuess,
    /// Planner: nodes of each single-branch neighbour guess (`neighbor_guess = "rrt"`).
    /// 4: a guessed path of ~12 steps (6 s), the part of a neighbour's future
    /// that matters before both replan; 2 and 6 were no better.
    pub guess_nodes: usize,
    // --- scenario suite: `hotspots` (targets from seeded clusters, a prior map) ---
    /// Clusters the targets are drawn from (0: uniform targets, no prior).
    pub hotspot_clusters: usize,
    /// Standard deviation, m, of each cluster (an isotropic normal around
    /// its centre, truncated to the free area).
    pub hotspot_spread: f64,
    /// Share of the targets drawn from the clusters in expectation; the
    /// others are uniform over the free area.
    pub hotspot_weight: f64,
    /// Observations and the state end with a `prior` part: the probability
    /// of a target per cell (flat when there are no clusters). Off by
    /// default, so that the default layout is unchanged; the suite's
    /// training layout turns it on for every preset.
    pub obs_prior: bool,
    /// `render_rgb` tints the cells by the prior map.
    pub render_prior: bool,
    // --- scenario suite: `moving` (targets that move and bounce) ---
    pub target_motion: TargetMotion,
    /// Target speed, m/s (with a moving `target_motion`).
    pub target_speed: f64,
    /// Largest heading change per step of a random walk, rad.
    pub target_turn: f64,
    // --- the agents' actions (SPEC section 7) ---
    /// How an agent's normalised action is read.
    pub action_mode: ActionMode,
    /// Clip out-of-range (finite) continuous actions into `[-1, 1]` instead of
    /// refusing them. A discrete index out of range is refused either way.
    pub clip_actions: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            n_agents: 6,
            n_targets: 8,
            width: 150.0,
            height: 100.0,
            grid: [20, 10],
            dt: 0.5,
            max_steps: 400,
            v_min: 0.0,
            v_max: 5.0,
            phi_max: 0.6,
            wheelbase: 2.5,
            sensor_radius: 20.0,
            neighbor_radius: None,
            sigma: 0.0,
            sigma_heading: 0.0,
            sigma_speed: 0.0,
            collision_distance: 2.0,
            tau: 10.0,
            tau_target: 10.0,
            detection_probability: 1.0,
            map_sharing: MapSharing::None,
            reward_mode: RewardMode::Individual,
            reward_uncertainty: 1.0,
            reward_target: 1.0,
            penalty_agent_collision: 0.1,
            penalty_obstacle_collision: 0.1,
            obstacles: Vec::new(),
            clutter_count: [0, 0],
            clutter_size: [4.0, 14.0],
            clutter_gap: 8.0,
            clutter_shapes: [1.0, 1.0, 1.0],
            clutter_version: 1,
            spawn: SpawnMode::Random,
            spawn_spacing: 5.0,
            start_poses: Vec::new(),
            scan_substeps: 4,
            obs_neighbors: 5,
            obs_rays: 0,
            obs_ray_range: 40.0,
            terminate_on_all_detected: false,
            pixels_per_meter: 4.0,
            planner_variant: PlannerVariant::Tuned,
            planner_nodes: 20,
            planner_branches: 6,
            planner_control_samples: 1,
            planner_duration_steps: [2, 4],
            planner_cost: PlannerCost::Frechet,
            planner_weight_frechet: 1.0,
            planner_weight_hull: 1.0,
            planner_weight_uncertainty: 10.0,
            planner_weight_separation: 10.0,
            planner_sampling: PlannerSampling::Importance,
            replan_every: 2,
            neighbor_guess: NeighborGuess::Rrt,
            guess_nodes: 4,
            hotspot_clusters: 0,
            hotspot_spread: 8.0,
            hotspot_weight: 1.0,
            obs_prior: false,
            render_prior: false,
            target_motion: TargetMotion::Static,
            target_speed: 1.0,
            target_turn: 0.5,
            action_mode: ActionMode::Hybrid,
            clip_actions: false,
        }
    }
}

/// Names accepted by [`Config::preset`].
pub const PRESET_NAMES: &[&str] = &["default", "obstacles", "cluttered", "hotspots", "moving"];

const MAX_AGENTS: usize = 256;
const MAX_TARGETS: usize = 256;
const MAX_CELLS: usize = 1 << 16;
/// Cells along one side of the grid.
const MAX_GRID_SIDE: usize = 4096;
/// Steering limit, rad (excluded: the car must not turn on the spot).
const MAX_STEERING: f64 = 1.5;
pub(crate) const MAX_SUBSTEPS: usize = 32;
/// Range-sensor rays per observation.
const MAX_RAYS: usize = 64;
const MAX_IMAGE_PIXELS: f64 = 16.0e6;
/// Every range below keeps the state finite and the work of one step
/// bounded (the table is in docs/core-api.md, "Config ranges").
pub(crate) const MAX_STEPS: usize = 1_000_000;
/// Area sides, m: a car must fit, and 10 km keeps every march along a wall short.
const AREA_SIDE: (f64, f64) = (1.0, 10_000.0);
/// Step length, s.
const DT: (f64, f64) = (1e-3, 10.0);
/// Top speed, m/s: with `DT` at most 1 km per step.
const MAX_SPEED: f64 = 100.0;
/// Wheelbase, m: below 1 cm the yaw rate `v tan(phi) / L` leaves the range
/// where the closed-form arc is exact.
const WHEELBASE: (f64, f64) = (0.01, 100.0);
/// Sensor and perception radii, m (drawing is clipped, so the cost does not grow with them).
const MAX_RADIUS: f64 = 100_000.0;
/// Noise: position m, heading rad, speed m/s.
const MAX_SIGMA: f64 = 1_000.0;
const MAX_SIGMA_HEADING: f64 = 10.0;
const MAX_SIGMA_SPEED: f64 = 100.0;
/// Contact and spawn distances, m.
const MAX_DISTANCE: f64 = 10_000.0;
/// Time constants, s.
const TAU: (f64, f64) = (1e-3, 1e7);
/// Reward weights and penalties (absolute value): the sum over 256 agents stays finite.
const MAX_WEIGHT: f64 = 1e6;
/// Obstacles, their vertices and the magnitude of their coordinates (m): the
/// clearance and the drawing cost grow with their number.
const MAX_OBSTACLES: usize = 64;
const MAX_VERTICES: usize = 64;
const MAX_COORDINATE: f64 = 1e6;
/// Start headings, rad (wrapped to (-pi, pi] exactly only below ~1e15).
const MAX_HEADING: f64 = 1e6;
/// Resolution of the picture, pixels per metre.
const MAX_PIXELS_PER_METER: f64 = 1_000.0;
/// Caps on the planner's sizes, 50 times the defaults or more: the nearest-
/// node search grows with the square of the nodes and the Frechet cost with
/// the product of branch lengths, and at these caps a step with every agent
/// planning stays under a second at the other defaults.
const MAX_PLANNER_NODES: usize = 1_000;
const MAX_PLANNER_BRANCHES: usize = 1_000;
const MAX_PLANNER_CONTROL_SAMPLES: usize = 1_000;
const MAX_PLANNER_DURATION_STEPS: usize = 100;
const MAX_GUESS_NODES: usize = 1_000;
const MAX_REPLAN_EVERY: usize = MAX_STEPS;
/// Target clusters of the `hotspots` scenario (the prior costs a pass over
/// the grid per cluster at each reset).
const MAX_HOTSPOT_CLUSTERS: usize = 16;

impl Config {
    /// A named scenario: `"default"` (the paper's open field), `"obstacles"`
    /// (the same field with a few circles and convex polygons),
    /// `"cluttered"` (obstacles generated per episode, crate::layout),
    /// `"hotspots"` (targets from seeded clusters, with a prior map) or
    /// `"moving"` (targets on a random walk). Each is a set of fields over
    /// the default.
    pub fn preset(name: &str) -> Result<Config> {
        match name {
            "default" => Ok(Config::default()),
            "obstacles" => Ok(Config {
                obstacles: vec![
                    Obstacle::circle([40.0, 65.0], 8.0),
                    Obstacle::circle([110.0, 30.0], 10.0),
                    Obstacle::rect([70.0, 45.0], [85.0, 80.0]),
                    Obstacle::polygon(vec![[20.0, 15.0], [45.0, 20.0], [30.0, 35.0]]),
                    Obstacle::polygon(vec![
                        [115.0, 70.0],
                        [130.0, 65.0],
                        [138.0, 80.0],
                        [122.0, 88.0],
                    ]),
                ],
                ..Config::default()
            }),
            // 12 to 20 circles, rectangles and polygons of 4-14 m per
            // episode, 8 m apart and from the walls (the default car turns
            // round in 7.3 m); the open field otherwise.
            "cluttered" => Ok(Config {
                clutter_count: [12, 20],
                clutter_size: [4.0, 14.0],
                clutter_gap: 8.0,
                clutter_shapes: [1.0, 1.0, 1.0],
                clutter_version: 1,
                ..Config::default()
            }),
            // Targets from 3 clusters of 8 m (one target in ten uniform), a
            // prior map every agent knows; the open field otherwise.
            "hotspots" => Ok(Config {
                hotspot_clusters: 3,
                hotspot_spread: 8.0,
                hotspot_weight: 0.9,
                ..Config::default()
            }),
            // Targets on a random walk at 1 m/s (a fifth of the cars' top
            // speed), turning up to 0.5 rad a step; the open field otherwise.
            "moving" => Ok(Config {
                target_motion: TargetMotion::RandomWalk,
                target_speed: 1.0,
                target_turn: 0.5,
                ..Config::default()
            }),
            other => Err(CoreError::config(
                "preset",
                format!("{other:?}"),
                format!("one of {PRESET_NAMES:?}"),
            )),
        }
    }

    /// Parses a JSON object (unknown fields rejected, missing fields default)
    /// and validates it. Anything but one object (an array, which serde would
    /// read field by field, a number, trailing text) is refused.
    pub fn from_json(text: &str) -> Result<Config> {
        let kind = match text.trim_start().chars().next() {
            Some('{') => None,
            Some('[') => Some("a JSON array"),
            Some('"') => Some("a JSON string"),
            Some('t' | 'f') => Some("a JSON boolean"),
            Some('n') => Some("JSON null"),
            Some('-' | '0'..='9') => Some("a JSON number"),
            None => Some("empty text"),
            Some(_) => Some("text that is not JSON"),
        };
        if let Some(kind) = kind {
            return Err(CoreError::ConfigParse(format!(
                "expected a JSON object {{\"field\": value, ...}}, got {kind}"
            )));
        }
        let mut parser = serde_json::Deserializer::from_str(text);
        let config: Config = serde_path_to_error::deserialize(&mut parser).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            if field.is_empty() || field == "." {
                CoreError::ConfigParse(inner.to_string())
            } else {
                CoreError::ConfigParse(format!("field `{field}`: {inner}"))
            }
        })?;
        parser
            .end()
            .map_err(|e| CoreError::ConfigParse(format!("text after the config object: {e}")))?;
        config.validate()?;
        Ok(config)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a Config always serialises")
    }

    /// The neighbour perception radius `R`.
    pub fn perception_radius(&self) -> f64 {
        self.neighbor_radius.unwrap_or(self.sensor_radius)
    }

    pub fn n_cells(&self) -> usize {
        self.grid[0] * self.grid[1]
    }

    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<()> {
        int_in("n_agents", self.n_agents)?;
        int_in("n_targets", self.n_targets)?;
        float_in("width", self.width)?;
        float_in("height", self.height)?;
        for (label, count) in [
            ("grid[0] (nx)", self.grid[0]),
            ("grid[1] (ny)", self.grid[1]),
        ] {
            int_as("grid", label, count)?;
        }
        if self.grid[0]
            .checked_mul(self.grid[1])
            .is_none_or(|c| c > MAX_CELLS)
        {
            return Err(CoreError::config(
                "grid",
                format!("{:?}", self.grid),
                format!("nx * ny <= {MAX_CELLS}"),
            ));
        }
        float_in("dt", self.dt)?;
        int_in("max_steps", self.max_steps)?;
        float_in("v_max", self.v_max)?;
        // Below 0 the car reverses (at most as fast as it drives forward).
        if !(self.v_min.is_finite() && self.v_min >= -self.v_max && self.v_min <= self.v_max) {
            return Err(CoreError::config(
                "v_min",
                Num(self.v_min),
                format!("[-v_max, v_max] = [{}, {}]", -self.v_max, self.v_max),
            ));
        }
        float_in("phi_max", self.phi_max)?;
        float_in("wheelbase", self.wheelbase)?;
        float_in("sensor_radius", self.sensor_radius)?;
        if let Some(radius) = self.neighbor_radius {
            float_in("neighbor_radius", radius)?;
        }
        float_in("sigma", self.sigma)?;
        float_in("sigma_heading", self.sigma_heading)?;
        float_in("sigma_speed", self.sigma_speed)?;
        float_in("collision_distance", self.collision_distance)?;
        float_in("tau", self.tau)?;
        float_in("tau_target", self.tau_target)?;
        float_in("detection_probability", self.detection_probability)?;
        for (name, weight) in [
            ("reward_uncertainty", self.reward_uncertainty),
            ("reward_target", self.reward_target),
            ("penalty_agent_collision", self.penalty_agent_collision),
            (
                "penalty_obstacle_collision",
                self.penalty_obstacle_collision,
            ),
        ] {
            float_in(name, weight)?;
        }
        self.validate_obstacles()?;
        float_in("spawn_spacing", self.spawn_spacing)?;
        if self.spawn == SpawnMode::Explicit {
            if self.start_poses.len() != self.n_agents {
                return Err(CoreError::config(
                    "start_poses",
                    format!("{} poses", self.start_poses.len()),
                    format!(
                        "exactly n_agents = {} poses [x, y, theta] with spawn = \"explicit\"",
                        self.n_agents
                    ),
                ));
            }
            for (i, pose) in self.start_poses.iter().enumerate() {
                let finite = pose.iter().all(|v| v.is_finite());
                if !(finite && pose[2].abs() <= MAX_HEADING) {
                    return Err(CoreError::config(
                        format!("start_poses[{i}]"),
                        format!("{pose:?}"),
                        format!("finite numbers [x, y, theta] with |theta| <= {MAX_HEADING:e} rad"),
                    ));
                }
            }
        }
        int_in("scan_substeps", self.scan_substeps)?;
        int_in("obs_neighbors", self.obs_neighbors)?;
        int_in("obs_rays", self.obs_rays)?;
        float_in("obs_ray_range", self.obs_ray_range)?;
        float_in("pixels_per_meter", self.pixels_per_meter)?;
        let pixels = self.width * self.height * self.pixels_per_meter * self.pixels_per_meter;
        if pixels > MAX_IMAGE_PIXELS {
            return Err(CoreError::config(
                "pixels_per_meter",
                Num(self.pixels_per_meter),
                format!(
                    "a value giving at most {MAX_IMAGE_PIXELS} pixels for a {} x {} m area",
                    self.width, self.height
                ),
            ));
        }
        self.validate_scenario()?;
        self.validate_clutter()?;
        self.validate_planner()
    }

    /// The fields of the `hotspots` and `moving` scenarios.
    fn validate_scenario(&self) -> Result<()> {
        int_in("hotspot_clusters", self.hotspot_clusters)?;
        float_in("hotspot_spread", self.hotspot_spread)?;
        float_in("hotspot_weight", self.hotspot_weight)?;
        float_in("target_speed", self.target_speed)?;
        float_in("target_turn", self.target_turn)?;
        Ok(())
    }

    /// The fields of the `cluttered` scenario (crate::layout). The gap and
    /// the sizes are checked against the car and the area only when
    /// obstacles are generated, so that the defaults never stand in the way.
    fn validate_clutter(&self) -> Result<()> {
        let [low, high] = self.clutter_count;
        let room = MAX_OBSTACLES - self.obstacles.len().min(MAX_OBSTACLES);
        if low > high || high > room {
            return Err(CoreError::config(
                "clutter_count",
                format!("{:?}", self.clutter_count),
                format!("[min, max] with min <= max <= {room} ({MAX_OBSTACLES} obstacles in all, {} in obstacles)", self.obstacles.len()),
            ));
        }
        let [s_low, s_high] = self.clutter_size;
        if !(s_low.is_finite()
            && s_high.is_finite()
            && s_low > 0.0
            && s_low <= s_high
            && s_high <= MAX_DISTANCE)
        {
            return Err(CoreError::config(
                "clutter_size",
                format!("[{}, {}]", Num(s_low), Num(s_high)),
                allowed_text("clutter_size"),
            ));
        }
        float_in("clutter_gap", self.clutter_gap)?;
        let shapes = self.clutter_shapes;
        if !(shapes
            .iter()
            .all(|w| w.is_finite() && (0.0..=MAX_WEIGHT).contains(w))
            && shapes.iter().sum::<f64>() > 0.0)
        {
            return Err(CoreError::config(
                "clutter_shapes",
                format!(
                    "[{}, {}, {}]",
                    Num(shapes[0]),
                    Num(shapes[1]),
                    Num(shapes[2])
                ),
                allowed_text("clutter_shapes"),
            ));
        }
        if !crate::layout::VERSIONS.contains(&self.clutter_version) {
            return Err(CoreError::config(
                "clutter_version",
                self.clutter_version,
                allowed_text("clutter_version"),
            ));
        }
        if !crate::layout::is_generated(self) {
            return Ok(());
        }
        let need = crate::layout::min_gap(self);
        if self.clutter_gap < need {
            return Err(CoreError::config(
                "clutter_gap",
                Num(self.clutter_gap),
                format!("at least {need} m with clutter_count above 0: the turning diameter 2 wheelbase / tan(phi_max) (at most a quarter of the smaller side), so that a car can turn round in every gap"),
            ));
        }
        let side = self.width.min(self.height);
        if s_high + 2.0 * self.clutter_gap > side {
            return Err(CoreError::config(
                "clutter_size",
                format!("[{}, {}]", Num(s_low), Num(s_high)),
                format!("a largest size of at most {} m with clutter_gap = {} m: the smaller side {side} m less the gap to both walls", side - 2.0 * self.clutter_gap, self.clutter_gap),
            ));
        }
        Ok(())
    }

    fn validate_obstacles(&self) -> Result<()> {
        if self.obstacles.len() > MAX_OBSTACLES {
            return Err(CoreError::config(
                "obstacles",
                format!("{} obstacles", self.obstacles.len()),
                format!("at most {MAX_OBSTACLES} obstacles"),
            ));
        }
        for (k, obstacle) in self.obstacles.iter().enumerate() {
            let field = format!("obstacles[{k}]");
            obstacle
                .validate()
                .map_err(|why| CoreError::config(&field, &why, "a circle with finite centre and radius > 0, or a convex polygon of >= 3 finite vertices (rect: min < max)"))?;
            let (numbers, vertices) = match obstacle {
                Obstacle::Circle { center, radius } => (vec![center[0], center[1], *radius], 1),
                Obstacle::Rect { min, max } => (vec![min[0], min[1], max[0], max[1]], 4),
                Obstacle::Polygon { vertices } => {
                    (vertices.iter().flatten().copied().collect(), vertices.len())
                }
            };
            if vertices > MAX_VERTICES {
                return Err(CoreError::config(
                    field,
                    format!("a polygon of {vertices} vertices"),
                    format!("at most {MAX_VERTICES} vertices"),
                ));
            }
            if let Some(v) = numbers.iter().find(|v| v.abs() > MAX_COORDINATE) {
                return Err(CoreError::config(
                    field,
                    format!("a coordinate or radius of {v}"),
                    format!("coordinates and radii in [-{MAX_COORDINATE:e}, {MAX_COORDINATE:e}] m"),
                ));
            }
        }
        Ok(())
    }

    fn validate_planner(&self) -> Result<()> {
        int_in("planner_nodes", self.planner_nodes)?;
        int_in("planner_branches", self.planner_branches)?;
        int_in("planner_control_samples", self.planner_control_samples)?;
        let [low, high] = self.planner_duration_steps;
        if !(1..=high).contains(&low) || high > MAX_PLANNER_DURATION_STEPS {
            return Err(CoreError::config(
                "planner_duration_steps",
                format!("{:?}", self.planner_duration_steps),
                allowed_text("planner_duration_steps"),
            ));
        }
        for (name, weight) in [
            ("planner_weight_frechet", self.planner_weight_frechet),
            ("planner_weight_hull", self.planner_weight_hull),
            (
                "planner_weight_uncertainty",
                self.planner_weight_uncertainty,
            ),
            ("planner_weight_separation", self.planner_weight_separation),
        ] {
            float_in(name, weight)?;
        }
        int_in("replan_every", self.replan_every)?;
        int_in("guess_nodes", self.guess_nodes)?;
        if self.planner_variant == PlannerVariant::Paper
            && self.planner_cost == PlannerCost::Uncertainty
        {
            // The paper scores by interaction alone; "uncertainty" would leave nothing to score.
            return Err(CoreError::config(
                "planner_cost",
                "\"uncertainty\" with planner_variant = \"paper\"",
                "\"frechet\" or \"hull\" (the paper's costs) with the paper variant",
            ));
        }
        Ok(())
    }
}

/// `value` within the integer range that the schema gives field `name`.
fn int_in(name: &str, value: usize) -> Result<()> {
    int_as(name, name, value)
}

/// As [`int_in`], the error naming `label` (a part of the field, `grid[0] (nx)`).
fn int_as(name: &str, label: &str, value: usize) -> Result<()> {
    match schema::allowed(name) {
        Some(Allowed::Int { low, high }) if (low..=high).contains(&value) => Ok(()),
        Some(range) => Err(CoreError::config(label, value, range.text())),
        None => Err(unrecorded(name)),
    }
}

/// `value` within the number range that the schema gives field `name`.
fn float_in(name: &str, value: f64) -> Result<()> {
    match schema::allowed(name) {
        Some(range) if range.holds(value) => Ok(()),
        Some(range) => Err(CoreError::config(name, Num(value), range.text())),
        None => Err(unrecorded(name)),
    }
}

/// The schema's text of what field `name` accepts.
fn allowed_text(name: &str) -> String {
    schema::allowed(name).map_or_else(String::new, |range| range.text())
}

/// A check of a name that the schema does not know (a defect of this file,
/// which the schema's tests catch).
fn unrecorded(name: &str) -> CoreError {
    CoreError::config(name, "a value", "a range recorded in config::schema")
}

/// A number as Rust's `{:?}` writes it: `1e300`, not 301 digits.
struct Num(f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_values() {
        let c = Config::default();
        assert_eq!((c.width, c.height), (150.0, 100.0));
        assert_eq!((c.n_agents, c.n_targets, c.sensor_radius), (6, 8, 20.0));
        assert_eq!(c.grid, [20, 10]);
        assert_eq!(c.perception_radius(), 20.0);
        c.validate().unwrap();
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let err = Config::from_json(r#"{"n_agnets": 3}"#).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("n_agnets"), "{text}");
    }

    #[test]
    fn missing_fields_take_defaults() {
        let c = Config::from_json(r#"{"n_agents": 3}"#).unwrap();
        assert_eq!(c.n_agents, 3);
        assert_eq!(c.dt, 0.5);
    }

    #[test]
    fn range_sensor_fields_name_their_allowed_values() {
        let c = Config::from_json(r#"{"obs_rays": 64, "obs_ray_range": 0.5}"#).unwrap();
        assert_eq!((c.obs_rays, c.obs_ray_range), (64, 0.5));
        let err = Config::from_json(r#"{"obs_rays": 65}"#).unwrap_err();
        assert_eq!(
            err,
            CoreError::config("obs_rays", 65, "an integer in [0, 64]")
        );
        for range in ["0", "-1", "1e5"] {
            let text = format!(r#"{{"obs_ray_range": {range}}}"#);
            let err = Config::from_json(&text).unwrap_err().to_string();
            assert!(
                err.contains("`obs_ray_range`") && err.contains("(0, 10000]"),
                "{err}"
            );
        }
        // a config written before the fields existed loads with them off
        let mut old: serde_json::Value =
            serde_json::from_str(&Config::default().to_json()).unwrap();
        let fields = old.as_object_mut().unwrap();
        assert!(fields.remove("obs_rays").is_some() && fields.remove("obs_ray_range").is_some());
        assert_eq!(
            Config::from_json(&old.to_string()).unwrap(),
            Config::default()
        );
    }

    #[test]
    fn invalid_values_name_field_and_range() {
        let err = Config::from_json(r#"{"dt": -1.0}"#).unwrap_err();
        assert_eq!(
            err,
            CoreError::config("dt", "-1.0", "a finite number in [0.001, 10]")
        );
        let err = Config::from_json(r#"{"v_min": 6.0}"#).unwrap_err();
        assert!(err.to_string().contains("v_min"));
        let err = Config::from_json(r#"{"map_sharing": "some"}"#).unwrap_err();
        assert!(err.to_string().contains("perceived"), "{err}");
        assert!(err.to_string().contains("`map_sharing`"), "{err}");
        let err = Config::from_json(r#"{"n_agents": -3}"#).unwrap_err();
        assert!(err.to_string().contains("`n_agents`"), "{err}");
        let err = Config::from_json(r#"{"obstacles": [{"type": "circle", "center": [1, 2]}]}"#)
            .unwrap_err();
        assert!(err.to_string().contains("obstacles[0]"), "{err}");
    }

    #[test]
    fn json_round_trip_is_exact() {
        let c = Config::preset("obstacles").unwrap();
        assert_eq!(Config::from_json(&c.to_json()).unwrap(), c);
    }

    #[test]
    fn presets_validate_and_unknown_preset_is_an_error() {
        for name in PRESET_NAMES {
            Config::preset(name).unwrap().validate().unwrap();
        }
        assert!(Config::preset("moon").is_err());
    }

    #[test]
    fn planner_defaults_validate_and_parse_by_name() {
        let c = Config::default();
        assert_eq!(c.planner_cost, PlannerCost::Frechet);
        assert_eq!(c.planner_sampling, PlannerSampling::Importance);
        assert_eq!(c.neighbor_guess, NeighborGuess::Rrt);
        let c = Config::from_json(
            r#"{"planner_cost": "hull", "planner_sampling": "uniform",
                "neighbor_guess": "constant_velocity", "planner_duration_steps": [1, 1]}"#,
        )
        .unwrap();
        assert_eq!(c.planner_cost, PlannerCost::Hull);
        assert_eq!(c.planner_sampling, PlannerSampling::Uniform);
        assert_eq!(c.neighbor_guess, NeighborGuess::ConstantVelocity);
        assert_eq!(c.planner_duration_steps, [1, 1]);
        let err = Config::from_json(r#"{"planner_cost": "area"}"#).unwrap_err();
        assert!(err.to_string().contains("frechet"), "{err}");
    }

    #[test]
    fn invalid_planner_values_name_field_and_range() {
        let cases = [
            (r#"{"planner_nodes": 0}"#, "planner_nodes"),
            (r#"{"planner_branches": 0}"#, "planner_branches"),
            (
                r#"{"planner_weight_separation": -1.0}"#,
                "planner_weight_separation",
            ),
            (
                r#"{"planner_control_samples": 0}"#,
                "planner_control_samples",
            ),
            (
                r#"{"planner_duration_steps": [0, 3]}"#,
                "planner_duration_steps",
            ),
            (
                r#"{"planner_duration_steps": [4, 3]}"#,
                "planner_duration_steps",
            ),
            (
                r#"{"planner_duration_steps": [1, 20000]}"#,
                "planner_duration_steps",
            ),
            (
                r#"{"planner_weight_frechet": -1.0}"#,
                "planner_weight_frechet",
            ),
            (r#"{"planner_weight_hull": -0.5}"#, "planner_weight_hull"),
            (
                r#"{"planner_weight_uncertainty": -2.0}"#,
                "planner_weight_uncertainty",
            ),
            (r#"{"replan_every": 0}"#, "replan_every"),
            (r#"{"guess_nodes": 1000000}"#, "guess_nodes"),
        ];
        for (text, field) in cases {
            match Config::from_json(text) {
                Err(CoreError::InvalidConfig {
                    field: f, allowed, ..
                }) => {
                    assert_eq!(f, field, "{text}");
                    assert!(!allowed.is_empty());
                }
                other => panic!("{text}: expected an invalid {field}, got {other:?}"),
            }
        }
        let err = Config {
            planner_duration_steps: [5, 2],
            ..Config::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("[5, 2]"), "{err}");
        let c = Config {
            guess_nodes: 0,
            ..Config::default()
        };
        c.validate().unwrap();
    }

    #[test]
    fn explicit_spawn_needs_one_pose_per_agent() {
        let err =
            Config::from_json(r#"{"spawn": "explicit", "n_agents": 2, "start_poses": [[1,1,0]]}"#)
                .unwrap_err();
        assert!(err.to_string().contains("start_poses"));
    }

    #[test]
    fn only_one_json_object_is_a_config() {
        for (text, kind) in [
            ("[]", "array"),
            ("[6, 8]", "array"),
            ("  7", "number"),
            ("\"n_agents\"", "string"),
            ("null", "null"),
            ("true", "boolean"),
            ("", "empty"),
        ] {
            let err = Config::from_json(text).unwrap_err().to_string();
            assert!(err.contains("expected a JSON object"), "{text}: {err}");
            assert!(err.contains(kind), "{text}: {err}");
        }
        for text in ["{} []", r#"{"n_agents": 2} {"n_agents": 3}"#, "{} x"] {
            let err = Config::from_json(text).unwrap_err().to_string();
            assert!(
                err.contains("text after the config object"),
                "{text}: {err}"
            );
        }
        assert_eq!(Config::from_json(" \n{}\n ").unwrap(), Config::default());
    }

    /// Each value beyond its range: refused, naming the field, the value and the range.
    #[test]
    fn every_range_is_enforced_with_field_value_and_range() {
        let cases: Vec<(&str, String, &str)> = vec![
            ("wheelbase", "5e-324".into(), "5e-324"),
            ("wheelbase", "101".into(), "101.0"),
            ("dt", "1e8".into(), "100000000.0"),
            ("dt", "9223372036854775808".into(), "9.223372036854776e18"),
            ("dt", "1e-9".into(), "1e-9"),
            ("v_max", "1e300".into(), "1e300"),
            ("width", "1e7".into(), "10000000.0"),
            ("height", "0.5".into(), "0.5"),
            ("sensor_radius", "1e7".into(), "10000000.0"),
            ("neighbor_radius", "1e7".into(), "10000000.0"),
            ("sigma", "1e6".into(), "1000000.0"),
            ("sigma_heading", "100".into(), "100.0"),
            ("sigma_speed", "1000".into(), "1000.0"),
            ("collision_distance", "1e9".into(), "1000000000.0"),
            ("tau", "1e-9".into(), "1e-9"),
            ("tau_target", "1e300".into(), "1e300"),
            ("reward_uncertainty", "1e300".into(), "1e300"),
            ("penalty_obstacle_collision", "-1e300".into(), "-1e300"),
            ("spawn_spacing", "1e9".into(), "1000000000.0"),
            ("pixels_per_meter", "5000".into(), "5000.0"),
            ("planner_weight_separation", "1e300".into(), "1e300"),
            ("max_steps", "10000000".into(), "10000000"),
            ("replan_every", "10000000".into(), "10000000"),
            ("planner_nodes", "1001".into(), "1001"),
            ("planner_branches", "1001".into(), "1001"),
            ("planner_control_samples", "1001".into(), "1001"),
            ("guess_nodes", "1001".into(), "1001"),
            (
                "planner_duration_steps",
                "[10000, 10000]".into(),
                "[10000, 10000]",
            ),
            ("planner_duration_steps", "[1, 101]".into(), "[1, 101]"),
        ];
        for (field, json, shown) in cases {
            let text = format!(r#"{{"{field}": {json}}}"#);
            match Config::from_json(&text) {
                Err(CoreError::InvalidConfig {
                    field: f,
                    value,
                    allowed,
                }) => {
                    assert_eq!(f, field, "{text}");
                    assert_eq!(value, shown, "{text}");
                    assert!(allowed.contains('[') || allowed.contains('('), "{allowed}");
                }
                other => panic!("{text}: expected an invalid {field}, got {other:?}"),
            }
        }
    }

    #[test]
    fn obstacles_and_start_poses_are_bounded() {
        let many = vec![Obstacle::circle([10.0, 10.0], 1.0); 65];
        let err = Config {
            obstacles: many,
            ..Config::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("at most 64 obstacles"), "{err}");
        let ring: Vec<[f64; 2]> = (0..65)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 65.0;
                [50.0 + 5.0 * a.cos(), 50.0 + 5.0 * a.sin()]
            })
            .collect();
        let err = Config {
            obstacles: vec![Obstacle::polygon(ring)],
            ..Config::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("obstacles[0]"), "{err}");
        let err = Config {
            obstacles: vec![Obstacle::circle([1e7, 10.0], 1.0)],
            ..Config::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("coordinates and radii"), "{err}");
        let err = Config {
            n_agents: 1,
            spawn: SpawnMode::Explicit,
            start_poses: vec![[10.0, 10.0, 1e300]],
            ..Config::default()
        }
        .validate()
        .unwrap_err();
        assert!(err.to_string().contains("start_poses[0]"), "{err}");
    }

    #[test]
    fn the_range_ends_are_valid() {
        let ends = [
            Config {
                wheelbase: 0.01,
                dt: 10.0,
                v_max: 100.0,
                phi_max: 1.49,
                sensor_radius: 1e5,
                neighbor_radius: Some(1e5),
                tau: 1e-3,
                tau_target: 1e7,
                sigma: 1e3,
                sigma_heading: 10.0,
                sigma_speed: 100.0,
                reward_uncertainty: 1e6,
                penalty_agent_collision: -1e6,
                ..Config::default()
            },
            Config {
                width: 1.0,
                height: 1e4,
                dt: 1e-3,
                pixels_per_meter: 40.0,
                planner_nodes: MAX_PLANNER_NODES,
                planner_branches: MAX_PLANNER_BRANCHES,
                planner_control_samples: MAX_PLANNER_CONTROL_SAMPLES,
                planner_duration_steps: [MAX_PLANNER_DURATION_STEPS; 2],
                guess_nodes: MAX_GUESS_NODES,
                replan_every: MAX_REPLAN_EVERY,
                max_steps: MAX_STEPS,
                ..Config::default()
            },
        ];
        for config in ends {
            config.validate().unwrap();
        }
    }
}
