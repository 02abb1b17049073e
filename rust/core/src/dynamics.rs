//! The kinematic car of the paper (eqs. Car_Eq_1-3):
//! `x' = v cos(theta)`, `y' = v sin(theta)`, `theta' = (v / L) tan(phi)`.
//! With constant controls the motion is a circular arc (a straight line when
//! `phi = 0`), integrated here in closed form, not by Euler steps.

use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use crate::geometry::Vec2;

/// Below this yaw rate (rad/s) the arc is treated as a straight line.
const STRAIGHT_YAW_RATE: f64 = 1e-12;
/// The largest turn, rad, from an arc's start at which
/// [`NearStart::position`] answers.
pub(crate) const NEAR_TURN: f64 = 1.0 / 64.0;

/// Position in m and heading in rad, wrapped to `(-pi, pi]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose {
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }
}

/// Speed and steering angle, held constant over an arc.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Control {
    pub v: f64,
    pub phi: f64,
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    if a > -PI && a <= PI {
        return a;
    }
    let w = a - TAU * ((a + PI) / TAU).floor();
    if w <= -PI {
        w + TAU
    } else if w > PI {
        w - TAU
    } else {
        w
    }
}

/// Yaw rate `v tan(phi) / L` in rad/s.
pub fn yaw_rate(control: Control, wheelbase: f64) -> f64 {
    control.v * control.phi.tan() / wheelbase
}

/// A constant-control motion from `start`: its yaw rate is computed once, so
/// sampling many instants costs one `sin_cos` each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arc {
    start: Pose,
    speed: f64,
    omega: f64,
    start_sin: f64,
    start_cos: f64,
}

impl Arc {
    pub fn new(start: Pose, control: Control, wheelbase: f64) -> Self {
        let (start_sin, start_cos) = start.theta.sin_cos();
        Arc {
            start,
            speed: control.v,
            omega: yaw_rate(control, wheelbase),
            start_sin,
            start_cos,
        }
    }

    /// An arc from its parts: `omega` and the sine and cosine of the start
    /// heading must be the values `Arc::new` computes (`yaw_rate` and
    /// `start.theta.sin_cos()`), for callers that already have them.
    pub(crate) fn with_parts(start: Pose, speed: f64, omega: f64, sin_cos: (f64, f64)) -> Self {
        Arc {
            start,
            speed,
            omega,
            start_sin: sin_cos.0,
            start_cos: sin_cos.1,
        }
    }

    /// The pose `t` seconds after the start.
    pub fn at(&self, t: f64) -> Pose {
        self.at_with_sin_cos(t).0
    }

    /// [`Arc::at`], with the sine and cosine of the end heading when they
    /// come for free: computed on the way (or the start's, straight ahead)
    /// and not invalidated by wrapping, which leaves most headings as they are.
    #[inline]
    pub(crate) fn at_with_sin_cos(&self, t: f64) -> (Pose, Option<(f64, f64)>) {
        let s = &self.start;
        let (pose, raw, sin_cos) = if self.omega.abs() < STRAIGHT_YAW_RATE {
            let d = self.speed * t;
            (
                Pose::new(s.x + d * self.start_cos, s.y + d * self.start_sin, s.theta),
                s.theta,
                (self.start_sin, self.start_cos),
            )
        } else {
            let theta = s.theta + self.omega * t;
            let (s1, c1) = theta.sin_cos();
            let radius = self.speed / self.omega;
            (
                Pose::new(
                    s.x + radius * (s1 - self.start_sin),
                    s.y - radius * (c1 - self.start_cos),
                    theta,
                ),
                theta,
                (s1, c1),
            )
        };
        (
            pose,
            (pose.theta.to_bits() == raw.to_bits()).then_some(sin_cos),
        )
    }

    /// The arc's positions near its start to within a bound, without a
    /// `sin_cos` ([`NearStart`]); `None` for a straight arc (whose exact
    /// positions are as cheap).
    pub(crate) fn near_start(&self) -> Option<NearStart> {
        if self.omega.abs() < STRAIGHT_YAW_RATE {
            return None;
        }
        let s = self.start;
        let radius = self.speed / self.omega;
        let bound = 1e-12 * (1.0 + radius.abs() + s.x.abs() + s.y.abs());
        bound.is_finite().then_some(NearStart {
            x: s.x,
            y: s.y,
            theta: s.theta,
            omega: self.omega,
            sin0: self.start_sin,
            cos0: self.start_cos,
            radius,
            bound,
        })
    }

    /// Positions at `spacing, 2 spacing, ..., count spacing` seconds, by rotating
    /// the heading one fixed angle at a time (one `sin_cos` for them all).
    pub fn positions_every(&self, spacing: f64, count: usize) -> impl Iterator<Item = Vec2> + '_ {
        let s = self.start;
        let straight = self.omega.abs() < STRAIGHT_YAW_RATE;
        let (step_sin, step_cos) = (self.omega * spacing).sin_cos();
        let radius = if straight {
            0.0
        } else {
            self.speed / self.omega
        };
        let (mut sin, mut cos) = (self.start_sin, self.start_cos);
        (1..=count).map(move |k| {
            if straight {
                let d = self.speed * spacing * k as f64;
                return Vec2::new(s.x + d * self.start_cos, s.y + d * self.start_sin);
            }
            (sin, cos) = (
                sin * step_cos + cos * step_sin,
                cos * step_cos - sin * step_sin,
            );
            Vec2::new(
                s.x + radius * (sin - self.start_sin),
                s.y - radius * (cos - self.start_cos),
            )
        })
    }

    pub fn start(&self) -> Pose {
        self.start
    }

    /// The sine and cosine of the start heading (`start.theta.sin_cos()`).
    pub(crate) fn start_sin_cos(&self) -> (f64, f64) {
        (self.start_sin, self.start_cos)
    }

    /// Speed along the arc, m/s.
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Seconds of one full turn of the circle, infinite for a straight line
    /// (below the yaw rate that [`Arc::at`] treats as straight).
    pub fn turn_period(&self) -> f64 {
        if self.omega.abs() < STRAIGHT_YAW_RATE {
            f64::INFINITY
        } else {
            TAU / self.omega.abs()
        }
    }
}

/// A curved arc's position `t` seconds after its start to within
/// [`NearStart::bound`] on each axis of `Arc::at(t).position()`, while the
/// turn since the start is small (at most [`NEAR_TURN`] rad).
///
/// `at` computes `x + r (sin(theta) - sin(theta_0))` (and the like for `y`)
/// with the library's `sin_cos`; here `sin(theta) - sin(theta_0)` comes from
/// the start's sine and cosine and short Taylor series of the turn
/// `d = theta - theta_0` (`theta` rounded as `at` rounds it). Both differ
/// from the exact difference by a few 1e-16 (the library's rounding, the
/// series' remainder below 5e-17 and the rounding of either); the bound
/// allows 1e-12 per metre of radius and of coordinates, thousands of times
/// more, so that a free-space test of the bounding box answers as the exact
/// position would.
#[derive(Debug, Clone, Copy)]
pub(crate) struct NearStart {
    x: f64,
    y: f64,
    theta: f64,
    omega: f64,
    sin0: f64,
    cos0: f64,
    radius: f64,
    /// m, on each axis.
    pub bound: f64,
}

impl NearStart {
    /// The position within the bound, `None` past a small turn.
    #[inline(always)]
    pub(crate) fn position(&self, t: f64) -> Option<Vec2> {
        let theta = self.theta + self.omega * t;
        let d = theta - self.theta;
        if d.is_nan() || d.abs() > NEAR_TURN {
            return None;
        }
        let d2 = d * d;
        // sin(d) and cos(d) - 1, remainders d^7 / 7! and d^8 / 8! (below 5e-17 at 1/64)
        let sin_d = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)));
        let cos_d1 = -0.5 * d2 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)));
        let dsin = self.sin0 * cos_d1 + self.cos0 * sin_d;
        let dcos = self.cos0 * cos_d1 - self.sin0 * sin_d;
        let p = Vec2::new(self.x + self.radius * dsin, self.y - self.radius * dcos);
        (p.x.is_finite() && p.y.is_finite()).then_some(p)
    }
}

/// Pushes to `out` the state after each of `steps` steps of `dt` from
/// `start`: bit for bit `state = Arc::new(state, control, L).at(dt)` step
/// after step, with the yaw rate `omega` (`yaw_rate(control, L)`) and the
/// start's `sin_cos` given, and each next step's sine and cosine taken from
/// the step before whenever that is the same value. Returns the sine and
/// cosine of the last state's heading.
pub(crate) fn push_steps(
    start: Pose,
    sin_cos: (f64, f64),
    speed: f64,
    omega: f64,
    dt: f64,
    steps: usize,
    out: &mut Vec<Pose>,
) -> (f64, f64) {
    let (mut state, mut sin_cos) = (start, sin_cos);
    for _ in 0..steps {
        let (next, end) = Arc::with_parts(state, speed, omega, sin_cos).at_with_sin_cos(dt);
        sin_cos = match end {
            Some(sc) => sc,
            None => next.theta.sin_cos(),
        };
        out.push(next);
        state = next;
    }
    sin_cos
}

/// The pose after driving `duration` seconds from `start` with constant `control`.
pub fn integrate(start: Pose, control: Control, duration: f64, wheelbase: f64) -> Pose {
    Arc::new(start, control, wheelbase).at(duration)
}

/// Turning radius `L / tan(phi)` (infinite when going straight).
pub fn turning_radius(phi: f64, wheelbase: f64) -> f64 {
    wheelbase / phi.tan().abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn straight_line_matches_closed_form() {
        let start = Pose::new(1.0, 2.0, 0.5);
        let end = integrate(start, Control { v: 3.0, phi: 0.0 }, 2.0, 2.5);
        assert!(close(end.x, 1.0 + 6.0 * 0.5f64.cos(), 1e-12));
        assert!(close(end.y, 2.0 + 6.0 * 0.5f64.sin(), 1e-12));
        assert_eq!(end.theta, 0.5);
    }

    #[test]
    fn full_circle_returns_to_start() {
        let (l, phi, v) = (2.5, 0.4, 4.0);
        let radius = turning_radius(phi, l);
        let period = std::f64::consts::TAU * radius / v;
        let start = Pose::new(10.0, 20.0, 1.0);
        let end = integrate(start, Control { v, phi }, period, l);
        assert!(
            close(end.x, start.x, 1e-9) && close(end.y, start.y, 1e-9),
            "{end:?}"
        );
        assert!(close(wrap_angle(end.theta - start.theta), 0.0, 1e-9));
    }

    #[test]
    fn half_circle_is_a_diameter_away() {
        // Heading east, turning left: the centre is radius north of the start.
        let (l, phi, v) = (2.5, 0.6, 5.0);
        let radius = turning_radius(phi, l);
        let half = std::f64::consts::PI * radius / v;
        let end = integrate(Pose::new(0.0, 0.0, 0.0), Control { v, phi }, half, l);
        assert!(
            close(end.x, 0.0, 1e-9) && close(end.y, 2.0 * radius, 1e-9),
            "{end:?}"
        );
        assert!(close(end.theta.abs(), std::f64::consts::PI, 1e-9));
    }

    #[test]
    fn matches_fine_euler_integration() {
        let start = Pose::new(0.0, 0.0, -2.0);
        let control = Control { v: 4.0, phi: -0.3 };
        let exact = integrate(start, control, 1.7, 2.5);
        let (mut x, mut y, mut th) = (start.x, start.y, start.theta);
        let n = 200_000;
        let h = 1.7 / n as f64;
        for _ in 0..n {
            x += h * control.v * th.cos();
            y += h * control.v * th.sin();
            th += h * yaw_rate(control, 2.5);
        }
        assert!(close(exact.x, x, 1e-4) && close(exact.y, y, 1e-4));
        assert!(close(wrap_angle(exact.theta - th), 0.0, 1e-9));
    }

    #[test]
    fn composition_of_two_half_steps_equals_one_step() {
        let c = Control { v: 2.0, phi: 0.25 };
        let s = Pose::new(3.0, 4.0, 2.9);
        let one = integrate(s, c, 1.0, 2.5);
        let two = integrate(integrate(s, c, 0.5, 2.5), c, 0.5, 2.5);
        assert!(close(one.x, two.x, 1e-12) && close(one.y, two.y, 1e-12));
        assert!(close(wrap_angle(one.theta - two.theta), 0.0, 1e-12));
    }

    #[test]
    fn evenly_spaced_positions_match_closed_form() {
        for phi in [0.0, 0.35, -0.6] {
            let arc = Arc::new(Pose::new(5.0, 6.0, 2.0), Control { v: 4.0, phi }, 2.5);
            for (k, p) in arc.positions_every(0.125, 8).enumerate() {
                let exact = arc.at(0.125 * (k + 1) as f64);
                assert!((p - exact.position()).norm() < 1e-12, "phi {phi} k {k}");
            }
        }
    }

    #[test]
    fn carried_steps_are_the_stepped_arcs_bit_for_bit() {
        // Headings that wrap past +-pi on the way, straight and standing cars.
        let l = 2.5;
        for (theta, v, phi) in [
            (3.0, 5.0, 0.6),
            (-3.0, 5.0, -0.6),
            (std::f64::consts::PI, 4.0, 0.3),
            (-2.0, 5.0, 0.0),
            (0.5, 0.0, 0.6),
            (1.0, 3.0, 1e-14),
            (2.9, 1e-9, 0.5),
        ] {
            let (start, control) = (Pose::new(10.0, 20.0, theta), Control { v, phi });
            let mut carried = Vec::new();
            let end = push_steps(
                start,
                start.theta.sin_cos(),
                v,
                yaw_rate(control, l),
                0.5,
                40,
                &mut carried,
            );
            let mut state = start;
            for (k, c) in carried.iter().enumerate() {
                state = Arc::new(state, control, l).at(0.5);
                let bits = |p: &Pose| [p.x.to_bits(), p.y.to_bits(), p.theta.to_bits()];
                assert_eq!(bits(c), bits(&state), "{theta} {v} {phi} step {k}");
            }
            let (s, c) = state.theta.sin_cos();
            assert_eq!(
                (end.0.to_bits(), end.1.to_bits()),
                (s.to_bits(), c.to_bits())
            );
        }
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0, -PI, 0.0, PI, 3.5, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-12 && w <= PI);
            assert!(close(
                (a - w).rem_euclid(TAU).min(TAU - (a - w).rem_euclid(TAU)),
                0.0,
                1e-9
            ));
        }
    }
}
