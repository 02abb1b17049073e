//! Boustrophedon strips: each agent sweeps its own band of the area, lane by
//! lane, then sweeps the lanes back in reverse order, forever.
//!
//! The area is cut into `n` equal bands (agent `i` gets band `i`, a plan agreed
//! before the episode: nothing about the others is used). Bands cut the longer
//! side (`Orientation::Auto`), giving lanes along the shorter side, or as
//! asked. Lanes are at most `lane_spacing` apart (default `1.8 sensor_radius`,
//! swaths that overlap by 10 %), their ends `end_margin` from the walls. From
//! its start an agent first drives to the nearer end of its lane sequence.
//!
//! Steering is pure pursuit on a carrot `lookahead` metres down the current
//! leg, clipped to `phi_max` (full lock when the carrot is behind), at `v_max`.
//! A step that is not safe (free, ending live) is replaced by the safe one
//! nearest in steering; a leg not finished within a generous budget of steps
//! (a waypoint an obstacle hides) is skipped. Nothing is random.

use serde::{Deserialize, Serialize};

use super::{
    check_agent, fallback_rank, read_state, write_state, Checker, Codec, Command, Controller,
    OwnView,
};
use crate::action::ActionMode;
use crate::config::Config;
use crate::dynamics::{wrap_angle, Control, Pose};
use crate::error::{CoreError, Result};
use crate::geometry::Vec2;

/// Most lanes per band.
pub const MAX_LANES: usize = 10_000;
/// Steering angles at top speed that replace an unsafe step.
const STEERINGS: usize = 9;

/// Which way the bands cut the area.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Orientation {
    /// Across the longer side.
    Auto,
    /// Side by side along x, lanes along y.
    Vertical,
    /// Stacked along y, lanes along x.
    Horizontal,
}

impl Orientation {
    pub const NAMES: [&'static str; 3] = ["auto", "vertical", "horizontal"];

    pub fn parse(name: &str) -> Option<Orientation> {
        match name {
            "auto" => Some(Orientation::Auto),
            "vertical" => Some(Orientation::Vertical),
            "horizontal" => Some(Orientation::Horizontal),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Orientation::Auto => "auto",
            Orientation::Vertical => "vertical",
            Orientation::Horizontal => "horizontal",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawnmowerSettings {
    pub orientation: Orientation,
    /// Largest distance between neighbouring lanes, m; `None`: `1.8 sensor_radius`.
    pub lane_spacing: Option<f64>,
    /// Pure-pursuit look-ahead, m; `None`: twice the turning radius (at least 1 m).
    pub lookahead: Option<f64>,
    /// Distance of the lane ends from the walls, m; `None`: the turning
    /// radius plus a step and 1.5 m, room for the U-turn.
    pub end_margin: Option<f64>,
}

impl Default for LawnmowerSettings {
    fn default() -> Self {
        LawnmowerSettings {
            orientation: Orientation::Auto,
            lane_spacing: None,
            lookahead: None,
            end_margin: None,
        }
    }
}

/// An agent's progress along its waypoints, visited back and forth forever.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Leg {
    /// The waypoint driven to.
    target: usize,
    /// +1 or -1 through the waypoints.
    forward: bool,
    /// Where the leg started (the last waypoint, or where a skip happened).
    origin: [f64; 2],
    /// Calls left before the leg is skipped.
    budget: i64,
}

/// Lawnmower strips for every agent of one config.
#[derive(Debug, Clone)]
pub struct Lawnmower {
    codec: Codec,
    checker: Checker,
    orientation: Orientation,
    lookahead: f64,
    /// Distance at which a waypoint counts as reached, m.
    accept: f64,
    v_max: f64,
    phi_max: f64,
    wheelbase: f64,
    waypoints: Vec<Vec<Vec2>>,
    /// The commands that may replace an unsafe one.
    options: Vec<Command>,
    legs: Vec<Option<Leg>>,
}

fn optional(field: &str, value: Option<f64>, default: f64, positive: bool) -> Result<f64> {
    let v = value.unwrap_or(default);
    let ok = v.is_finite() && if positive { v > 0.0 } else { v >= 0.0 };
    if ok {
        Ok(v)
    } else {
        let allowed = if positive { "> 0" } else { ">= 0" };
        Err(CoreError::config(
            field,
            v,
            format!("None or a finite number {allowed} (m)"),
        ))
    }
}

impl Lawnmower {
    pub fn new(
        config: &Config,
        mode: ActionMode,
        settings: LawnmowerSettings,
    ) -> Result<Lawnmower> {
        let checker = Checker::new(config);
        // the turning radius, finite even without steering (the Python rule)
        let radius = config.wheelbase / config.phi_max.tan().max(1e-9);
        let spacing = optional(
            "lane_spacing",
            settings.lane_spacing,
            1.8 * config.sensor_radius,
            true,
        )?;
        let lookahead = optional(
            "lookahead",
            settings.lookahead,
            (2.0 * radius).max(1.0),
            false,
        )?;
        let step = config.v_max * config.dt;
        let margin = optional(
            "end_margin",
            settings.end_margin,
            radius + step + 1.5,
            false,
        )?;
        let orientation = match settings.orientation {
            Orientation::Auto if config.width >= config.height => Orientation::Vertical,
            Orientation::Auto => Orientation::Horizontal,
            other => other,
        };
        let n = config.n_agents;
        let waypoints = (0..n)
            .map(|band| band_waypoints(band, n, config, orientation, spacing, margin))
            .collect::<Result<Vec<_>>>()?;
        let codec = Codec::new(mode, config);
        let options = match mode {
            ActionMode::Discrete => (0..codec.primitives().len())
                .map(|k| codec.command(super::Action::Discrete(k)))
                .collect(),
            ActionMode::Control | ActionMode::Hybrid => {
                let mut options: Vec<Command> = (0..STEERINGS)
                    .map(|k| {
                        let phi = config.phi_max * (2.0 * k as f64 / (STEERINGS - 1) as f64 - 1.0);
                        codec.encode(Control {
                            v: config.v_max,
                            phi,
                        })
                    })
                    .collect();
                // when the car can reverse, the same steerings backwards (a car
                // facing a wall backs away from it)
                if config.v_min < 0.0 {
                    let backwards: Vec<Command> = options
                        .iter()
                        .map(|o| {
                            codec.encode(Control {
                                v: config.v_min,
                                phi: o.control.phi,
                            })
                        })
                        .collect();
                    options.extend(backwards);
                }
                // and the slowest forward speed: when every move loses room (a
                // start pose facing a wall too closely to turn), waiting beats
                // pressing into it
                options.push(codec.encode(Control {
                    v: config.v_min.max(0.0),
                    phi: 0.0,
                }));
                options
            }
        };
        Ok(Lawnmower {
            codec,
            checker,
            orientation,
            lookahead,
            accept: step.max(1.0),
            v_max: config.v_max,
            phi_max: config.phi_max,
            wheelbase: config.wheelbase,
            waypoints,
            options,
            legs: vec![None; n],
        })
    }

    /// The orientation in use (never `Auto`).
    pub fn orientation(&self) -> Orientation {
        self.orientation
    }

    pub fn lookahead(&self) -> f64 {
        self.lookahead
    }

    /// Agent `agent`'s lane ends, in driving order.
    pub fn waypoints(&self, agent: usize) -> Option<&[Vec2]> {
        self.waypoints.get(agent).map(|w| &w[..])
    }

    /// The waypoint agent `agent` drives to (`None` before its first step).
    pub fn target(&self, agent: usize) -> Option<usize> {
        self.legs.get(agent).copied().flatten().map(|l| l.target)
    }

    /// Pure-pursuit steering towards `carrot`, clipped to `phi_max`.
    fn pursue(&self, pose: Pose, carrot: Vec2) -> f64 {
        let gap = carrot - pose.position();
        let distance = gap.x.hypot(gap.y);
        let alpha = wrap_angle(gap.y.atan2(gap.x) - pose.theta);
        if alpha.abs() > std::f64::consts::FRAC_PI_2 || distance < 1e-9 {
            // the carrot is behind: full lock towards it
            return if alpha >= 0.0 {
                self.phi_max
            } else {
                -self.phi_max
            };
        }
        let phi = (2.0 * self.wheelbase * alpha.sin() / distance).atan();
        phi.clamp(-self.phi_max, self.phi_max)
    }

    /// The desired command where it is safe, else the safe one nearest in
    /// steering (moving before standing), else [`fallback_rank`]'s best.
    fn filtered(&mut self, pose: Pose, desired: Control) -> Command {
        let desired = self.codec.encode(desired);
        if self.checker.is_safe(pose, desired.control, 1, 1) {
            return desired;
        }
        let mut best = (f64::NEG_INFINITY, desired);
        for candidate in std::iter::once(desired).chain(self.options.iter().copied()) {
            let c = candidate.control;
            let rank = if self.checker.is_safe(pose, c, 1, 1) {
                // forwards before backwards before standing
                let moving = if c.v > 1e-9 {
                    10.0
                } else if c.v < -1e-9 {
                    5.0
                } else {
                    0.0
                };
                1e9 + moving - (c.phi - desired.control.phi).abs()
            } else {
                fallback_rank(&mut self.checker, pose, c)
            };
            if rank > best.0 {
                best = (rank, candidate);
            }
        }
        best.1
    }

    /// The per-agent legs as bytes.
    pub fn state_bytes(&self) -> Vec<u8> {
        write_state(&self.legs)
    }

    /// Reads back [`Lawnmower::state_bytes`]; refuses legs that do not fit.
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let legs: Vec<Option<Leg>> = read_state(bytes)?;
        if legs.len() != self.legs.len() {
            return Err(CoreError::Serialization(format!(
                "lawnmower state for {} agents, the controller has {}",
                legs.len(),
                self.legs.len()
            )));
        }
        for (i, leg) in legs.iter().enumerate() {
            if let Some(leg) = leg {
                let fits = leg.target < self.waypoints[i].len()
                    && leg.origin.iter().all(|v| v.is_finite())
                    && leg.budget.abs() < 1 << 53;
                if !fits {
                    return Err(CoreError::Serialization(format!(
                        "agent {i}'s lawnmower leg {leg:?} does not fit its {} waypoints",
                        self.waypoints[i].len()
                    )));
                }
            }
        }
        self.legs = legs;
        Ok(())
    }
}

impl Leg {
    fn start(waypoints: &[Vec2], position: Vec2) -> Leg {
        let last = waypoints.len() - 1;
        let (target, forward) =
            if (waypoints[0] - position).norm() <= (waypoints[last] - position).norm() {
                (0, true)
            } else {
                (last, false)
            };
        let mut leg = Leg {
            target,
            forward,
            origin: [position.x, position.y],
            budget: 0,
        };
        leg.budget = leg.budget_for(waypoints);
        leg
    }

    fn origin(&self) -> Vec2 {
        Vec2::new(self.origin[0], self.origin[1])
    }

    /// Calls allowed for this leg: generous (a detour round the U-turn counts).
    fn budget_for(&self, waypoints: &[Vec2]) -> i64 {
        (3.0 * (waypoints[self.target] - self.origin()).norm()) as i64 + 60
    }

    /// Moves on to the next waypoint when the current one is reached, passed,
    /// or out of budget.
    fn advance_past(&mut self, waypoints: &[Vec2], position: Vec2, accept: f64) {
        self.budget -= 1;
        let goal = waypoints[self.target];
        let leg = goal - self.origin();
        let length2 = leg.dot(&leg);
        let passed = length2 < 1e-12 || (position - self.origin()).dot(&leg) >= length2;
        if passed || (goal - position).norm() < accept || self.budget <= 0 {
            let next_origin = if self.budget <= 0 { position } else { goal };
            self.origin = [next_origin.x, next_origin.y];
            let last = waypoints.len() - 1;
            if last == 0 {
                return;
            }
            let at_end = if self.forward {
                self.target == last
            } else {
                self.target == 0
            };
            if at_end {
                self.forward = !self.forward;
            }
            self.target = if self.forward {
                self.target + 1
            } else {
                self.target - 1
            };
            self.budget = self.budget_for(waypoints);
        }
    }

    /// The point `lookahead` metres beyond the position's projection on the leg.
    fn carrot(&self, waypoints: &[Vec2], position: Vec2, lookahead: f64) -> Vec2 {
        let goal = waypoints[self.target];
        let leg = goal - self.origin();
        let length = leg.norm();
        let along = (position - self.origin()).dot(&leg) / length.max(1e-9);
        let ahead = along.max(0.0) + lookahead;
        if ahead >= length {
            goal
        } else {
            self.origin() + leg * (ahead / length)
        }
    }
}

/// The lane ends of band `band` of `bands`, in driving order.
fn band_waypoints(
    band: usize,
    bands: usize,
    config: &Config,
    orientation: Orientation,
    spacing: f64,
    end_margin: f64,
) -> Result<Vec<Vec2>> {
    let vertical = orientation == Orientation::Vertical;
    let (across, along) = if vertical {
        (config.width, config.height)
    } else {
        (config.height, config.width)
    };
    let low = across * band as f64 / bands as f64;
    let size = across / bands as f64;
    let lanes = (size / spacing - 1e-9).ceil().max(1.0);
    if lanes > MAX_LANES as f64 {
        return Err(CoreError::config(
            "lane_spacing",
            spacing,
            format!("at most {MAX_LANES} lanes per band of {size} m"),
        ));
    }
    let lanes = lanes as usize;
    // lanes spread evenly over the band, none closer to a wall than allows turning
    let (lo, hi) = (
        end_margin.min(across / 2.0),
        (across - end_margin).max(across / 2.0),
    );
    let (near, far) = (
        end_margin.min(along / 2.0),
        (along - end_margin).max(along / 2.0),
    );
    let mut points = Vec::with_capacity(2 * lanes);
    for k in 0..lanes {
        let offset = (low + (k as f64 + 0.5) * size / lanes as f64).clamp(lo, hi);
        let ends = if k % 2 == 0 { [near, far] } else { [far, near] };
        for e in ends {
            points.push(if vertical {
                Vec2::new(offset, e)
            } else {
                Vec2::new(e, offset)
            });
        }
    }
    Ok(points)
}

impl Controller for Lawnmower {
    fn n_agents(&self) -> usize {
        self.legs.len()
    }

    fn checker_mut(&mut self) -> Option<&mut Checker> {
        Some(&mut self.checker)
    }

    fn reset(&mut self, _seed: u64) {
        self.restart();
    }

    fn restart(&mut self) {
        self.legs.fill(None);
    }

    fn command(&mut self, agent: usize, view: &OwnView) -> Result<Command> {
        check_agent(agent, self.legs.len())?;
        let pose = view.pose;
        let position = pose.position();
        let waypoints = &self.waypoints[agent];
        let leg = self.legs[agent].get_or_insert_with(|| Leg::start(waypoints, position));
        leg.advance_past(waypoints, position, self.accept);
        let carrot = leg.carrot(waypoints, position, self.lookahead);
        let desired = Control {
            v: self.v_max,
            phi: self.pursue(pose, carrot),
        };
        Ok(self.filtered(pose, desired))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::observed_pose;
    use crate::sim::Simulator;

    fn run(config: &Config, seed: u64, steps: usize) -> (Lawnmower, Vec<Vec<Vec2>>, u32) {
        let mut sim = Simulator::new(config.clone()).unwrap();
        sim.reset(seed).unwrap();
        let mut mower =
            Lawnmower::new(config, ActionMode::Hybrid, LawnmowerSettings::default()).unwrap();
        let mut track = vec![Vec::new(); config.n_agents];
        let mut hits = 0;
        for _ in 0..steps {
            let controls = mower.controls(&sim).unwrap();
            hits += sim
                .step(&controls)
                .unwrap()
                .obstacle_collisions
                .iter()
                .sum::<u32>();
            for (i, t) in track.iter_mut().enumerate() {
                t.push(sim.poses()[i].position());
            }
        }
        (mower, track, hits)
    }

    #[test]
    fn bands_cut_the_long_side_into_lanes() {
        let config = Config::default();
        let mower =
            Lawnmower::new(&config, ActionMode::Control, LawnmowerSettings::default()).unwrap();
        assert_eq!(mower.orientation(), Orientation::Vertical);
        // 6 bands of 25 m, lanes at most 36 m apart: one lane each, two ends.
        for agent in 0..6 {
            let w = mower.waypoints(agent).unwrap();
            assert_eq!(w.len(), 2);
            assert!((w[0].x - (25.0 * agent as f64 + 12.5)).abs() < 1e-9);
            assert!(w[0].y < w[1].y && w[0].x == w[1].x);
        }
        let narrow = LawnmowerSettings {
            lane_spacing: Some(5.0),
            orientation: Orientation::Horizontal,
            ..Default::default()
        };
        let mower = Lawnmower::new(&config, ActionMode::Control, narrow).unwrap();
        let w = mower.waypoints(1).unwrap();
        // band 1 of 6 across the height: y in [16.7, 33.3], 4 lanes of 4.2 m
        assert_eq!(w.len(), 8);
        assert!(w.iter().all(|p| p.y > 16.6 && p.y < 33.4));
        assert!(w[1].x > w[0].x && w[2].x > w[3].x, "boustrophedon");
    }

    #[test]
    fn agents_visit_their_strip_waypoints_in_order() {
        let config = Config {
            n_agents: 3,
            max_steps: 600,
            ..Config::default()
        };
        let settings = LawnmowerSettings {
            lane_spacing: Some(20.0),
            ..Default::default()
        };
        let mut sim = Simulator::new(config.clone()).unwrap();
        sim.reset(2).unwrap();
        let mut mower = Lawnmower::new(&config, ActionMode::Control, settings).unwrap();
        let mut visits = vec![Vec::new(); 3];
        let mut hits = 0;
        for _ in 0..600 {
            let before: Vec<Option<usize>> = (0..3).map(|i| mower.target(i)).collect();
            let controls = mower.controls(&sim).unwrap();
            for i in 0..3 {
                if let (Some(b), Some(a)) = (before[i], mower.target(i)) {
                    if a != b {
                        let reached = (observed_pose(&sim, i).position()
                            - mower.waypoints(i).unwrap()[b])
                            .norm();
                        visits[i].push((b, reached));
                    }
                }
            }
            hits += sim
                .step(&controls)
                .unwrap()
                .obstacle_collisions
                .iter()
                .sum::<u32>();
        }
        assert_eq!(hits, 0);
        for (i, v) in visits.iter().enumerate() {
            let count = mower.waypoints(i).unwrap().len();
            assert_eq!(count, 6, "50 m bands, 20 m lanes: 3 lanes");
            // every lane end in turn, then back: 0..5, 4..0, ...
            assert!(v.len() >= count, "agent {i}: {v:?}");
            let (first, _) = v[0];
            let mut expected = first;
            let mut forward = first == 0;
            for &(k, reached) in v {
                assert_eq!(k, expected, "agent {i}: {v:?}");
                assert!(
                    reached < 3.0,
                    "agent {i} left waypoint {k} {reached} m away"
                );
                if (forward && expected == count - 1) || (!forward && expected == 0) {
                    forward = !forward;
                }
                expected = if forward { expected + 1 } else { expected - 1 };
            }
        }
    }

    #[test]
    fn agents_keep_off_walls_and_obstacles() {
        for preset in ["default", "obstacles"] {
            let config = Config {
                n_agents: 8,
                ..Config::preset(preset).unwrap()
            };
            for seed in 0..3 {
                let (_, track, hits) = run(&config, seed, 300);
                assert_eq!(hits, 0, "{preset} seed {seed}");
                assert!(track.iter().all(|t| (t[0] - t[t.len() - 1]).norm() > 1.0));
            }
        }
    }

    #[test]
    fn bad_settings_are_refused() {
        let config = Config::default();
        for settings in [
            LawnmowerSettings {
                lane_spacing: Some(0.0),
                ..Default::default()
            },
            LawnmowerSettings {
                lane_spacing: Some(1e-6),
                ..Default::default()
            },
            LawnmowerSettings {
                lookahead: Some(f64::INFINITY),
                ..Default::default()
            },
            LawnmowerSettings {
                end_margin: Some(-1.0),
                ..Default::default()
            },
        ] {
            assert!(Lawnmower::new(&config, ActionMode::Control, settings).is_err());
        }
        assert_eq!(Orientation::parse("diagonal"), None);
    }
}
