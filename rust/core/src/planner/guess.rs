//! Guessing a neighbour's trajectory from its perceived state (SPEC section 8,
//! step 2): the paper's single-branch RRT over the guesser's own map, or a
//! constant-velocity prediction.

use rand::Rng;

use crate::dynamics::{Control, Pose};
use crate::world::World;

use super::rrt::{Car, Growth, Rrt, Tree};
use super::sampling::Sampler;

/// The Guess Neighbour Strategy: a single-branch RRT (`Flag = 1`) of up to
/// `nodes` nodes from the perceived pose `from`, sampled from the guesser's
/// own map (`sampler`): agent `i` assumes `j` reasons as it does. Returns the
/// state at every step, start included, and the nodes grown.
pub fn rrt_guess<R: Rng + ?Sized>(
    rrt: &mut Rrt<'_>,
    sampler: &Sampler,
    from: Pose,
    nodes: usize,
    rng: &mut R,
) -> (Vec<Pose>, usize) {
    rrt_guess_in(rrt, sampler, from, nodes, rng, &mut Tree::new(from))
}

/// [`rrt_guess`] grown in `tree` (reset to `from` first), so that one
/// allocation serves every guess.
pub fn rrt_guess_in<R: Rng + ?Sized>(
    rrt: &mut Rrt<'_>,
    sampler: &Sampler,
    from: Pose,
    nodes: usize,
    rng: &mut R,
    tree: &mut Tree,
) -> (Vec<Pose>, usize) {
    tree.reset(from);
    rrt.grow(tree, sampler, nodes, Growth::Branch, rng);
    (tree.branch_states(tree.len() - 1), tree.len() - 1)
}

/// The neighbour keeps its perceived heading and speed (clamped to the car's
/// speed range), straight, for `steps` steps; a wall or obstacle stops it at
/// its last free point, where it stays. The state at every step, start included.
pub fn constant_velocity_guess(
    world: &World,
    car: &Car,
    from: Pose,
    speed: f64,
    steps: usize,
) -> Vec<Pose> {
    let v = if speed.is_nan() {
        car.v_min
    } else {
        speed.clamp(car.v_min.min(car.v_max), car.v_max)
    };
    let control = Control { v, phi: 0.0 };
    let mut states = Vec::with_capacity(steps + 1);
    let mut state = from;
    let mut stopped = false;
    states.push(state);
    for _ in 0..steps {
        if !stopped {
            let drive = world.drive(state, control, car.dt, car.wheelbase);
            state = drive.end;
            stopped = drive.blocked;
        }
        states.push(state);
    }
    states
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn constant_velocity_goes_straight_and_stops_at_the_wall() {
        let world = World::new(150.0, 100.0, vec![]);
        let car = Car::from_config(&Config::default());
        // 4 m/s east from x = 140: 2 m per step, the wall at x = 150 after 5 steps.
        let states = constant_velocity_guess(&world, &car, Pose::new(140.0, 50.0, 0.0), 4.0, 8);
        assert_eq!(states.len(), 9);
        for (k, s) in states.iter().enumerate() {
            let expected = (140.0 + 2.0 * k as f64).min(150.0);
            assert!((s.x - expected).abs() < 1e-6, "step {k}: {s:?}");
            assert_eq!((s.y, s.theta), (50.0, 0.0));
        }
        // A perceived speed beyond the car's limits is clamped.
        let fast = constant_velocity_guess(&world, &car, Pose::new(10.0, 50.0, 0.0), 50.0, 1);
        assert!((fast[1].x - 12.5).abs() < 1e-12);
        let nan = constant_velocity_guess(&world, &car, Pose::new(10.0, 50.0, 0.0), f64::NAN, 1);
        assert_eq!(nan[1].x, 10.0);
    }
}
