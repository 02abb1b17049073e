//! What a scripted controller sees of its agent ([`OwnView`]): its own pose
//! and its own map `U_i`, read from its observation, or built from the
//! simulator exactly as the observation encodes them, float32 rounding
//! included.

use crate::config::Config;
use crate::dynamics::Pose;
use crate::error::{CoreError, Result};
use crate::observation::POSE_LEN;
use crate::sim::Simulator;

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
}
