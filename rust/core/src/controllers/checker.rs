//! The scripted controllers' collision checks ([`Checker`]): held controls
//! stepped with the environment's arcs, the planner's edge check, and live
//! poses (a free full-lock turning circle).

use crate::config::Config;
use crate::dynamics::{turning_radius, Arc, Control, Pose};
use crate::geometry::Vec2;
use crate::planner::{Car, Rrt, RrtSettings};
use crate::world::World;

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

#[cfg(test)]
mod tests {
    use super::*;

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
