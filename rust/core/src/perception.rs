//! What an agent knows of its neighbours (SPEC section 3): for every agent
//! within the perception radius, a noisy estimate of its position, heading and
//! speed. Nothing else passes between agents.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::dynamics::{wrap_angle, Pose};

/// One neighbour as agent `i` perceives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Perceived {
    /// Index of the perceived agent.
    pub agent: usize,
    /// Estimated pose.
    pub pose: Pose,
    /// Estimated speed.
    pub speed: f64,
    /// Distance from the perceiver to the estimated position.
    pub distance: f64,
}

/// Noise levels: standard deviations of position (m), heading (rad) and speed (m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    pub position: f64,
    pub heading: f64,
    pub speed: f64,
}

/// Every agent's perceived neighbours, nearest first (ties by index).
/// Draws happen in a fixed order (perceiver, then perceived) from `rng`.
pub fn perceive<R: Rng>(
    poses: &[Pose],
    speeds: &[f64],
    radius: f64,
    noise: Noise,
    rng: &mut R,
) -> Vec<Vec<Perceived>> {
    let mut out = Vec::new();
    perceive_into(poses, speeds, radius, noise, rng, &mut out);
    out
}

/// [`perceive`] into `out`, reusing its lists (one per agent, resized to the
/// number of agents) instead of allocating new ones: the same lists, from the
/// same draws.
pub fn perceive_into<R: Rng>(
    poses: &[Pose],
    speeds: &[f64],
    radius: f64,
    noise: Noise,
    rng: &mut R,
    out: &mut Vec<Vec<Perceived>>,
) {
    let mut draw = |sd: f64| -> f64 {
        if sd > 0.0 {
            sd * rng.sample::<f64, _>(StandardNormal)
        } else {
            0.0
        }
    };
    out.resize_with(poses.len(), Vec::new);
    for ((i, me), seen) in poses.iter().enumerate().zip(out.iter_mut()) {
        seen.clear();
        for (j, other) in poses.iter().enumerate() {
            if i == j || (other.position() - me.position()).norm() > radius {
                continue;
            }
            let x = other.x + draw(noise.position);
            let y = other.y + draw(noise.position);
            let theta = wrap_angle(other.theta + draw(noise.heading));
            let speed = speeds[j] + draw(noise.speed);
            let pose = Pose { x, y, theta };
            let distance = (pose.position() - me.position()).norm();
            seen.push(Perceived {
                agent: j,
                pose,
                speed,
                distance,
            });
        }
        seen.sort_by(|a, b| {
            a.distance
                .total_cmp(&b.distance)
                .then(a.agent.cmp(&b.agent))
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{stream, Stream};

    #[test]
    fn only_agents_within_radius_are_perceived_nearest_first() {
        let poses = [
            Pose::new(0.0, 0.0, 0.0),
            Pose::new(15.0, 0.0, 0.0),
            Pose::new(5.0, 0.0, 0.0),
            Pose::new(30.0, 0.0, 0.0),
        ];
        let none = Noise {
            position: 0.0,
            heading: 0.0,
            speed: 0.0,
        };
        let seen = perceive(
            &poses,
            &[1.0; 4],
            20.0,
            none,
            &mut stream(1, Stream::Perception),
        );
        let agents: Vec<usize> = seen[0].iter().map(|p| p.agent).collect();
        assert_eq!(agents, vec![2, 1]);
        assert_eq!(seen[0][0].pose, poses[2]);
        assert_eq!(seen[3].iter().map(|p| p.agent).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn reused_lists_hold_what_fresh_ones_would() {
        // Noisy draws over a cluster, into lists left from a larger team (stale
        // neighbours, one list too many) and then from a smaller one.
        let poses: Vec<Pose> = (0..7)
            .map(|k| Pose::new(10.0 + 3.0 * k as f64, 20.0 + (k % 3) as f64, 0.4 * k as f64))
            .collect();
        let speeds: Vec<f64> = (0..7).map(|k| 0.5 * k as f64).collect();
        let noise = Noise {
            position: 2.0,
            heading: 0.3,
            speed: 0.4,
        };
        let mut reused = Vec::new();
        for n in [7, 5, 7, 2] {
            let fresh = perceive(
                &poses[..n],
                &speeds[..n],
                12.0,
                noise,
                &mut stream(n as u64, Stream::Perception),
            );
            let mut rng = stream(n as u64, Stream::Perception);
            perceive_into(
                &poses[..n],
                &speeds[..n],
                12.0,
                noise,
                &mut rng,
                &mut reused,
            );
            assert_eq!(reused, fresh, "{n} agents");
        }
    }

    #[test]
    fn noise_has_the_configured_mean_and_spread() {
        let poses = [Pose::new(50.0, 50.0, 0.0), Pose::new(52.0, 51.0, 1.0)];
        let noise = Noise {
            position: 4.0,
            heading: 0.2,
            speed: 0.5,
        };
        let mut rng = stream(3, Stream::Perception);
        let n = 20_000;
        let (mut sx, mut sxx, mut sh, mut shh, mut sv) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let seen = perceive(&poses, &[2.0, 3.0], 1e9, noise, &mut rng);
            let p = seen[0][0];
            let (dx, dh) = (p.pose.x - 52.0, wrap_angle(p.pose.theta - 1.0));
            sx += dx;
            sxx += dx * dx;
            sh += dh;
            shh += dh * dh;
            sv += p.speed - 3.0;
        }
        let nf = n as f64;
        let (mx, mh) = (sx / nf, sh / nf);
        // Mean within ~4 standard errors, spread within 3 %.
        assert!(mx.abs() < 4.0 * 4.0 / nf.sqrt(), "mean {mx}");
        assert!(((sxx / nf - mx * mx).sqrt() - 4.0).abs() < 0.12);
        assert!(mh.abs() < 4.0 * 0.2 / nf.sqrt());
        assert!(((shh / nf - mh * mh).sqrt() - 0.2).abs() < 0.006);
        assert!((sv / nf).abs() < 4.0 * 0.5 / nf.sqrt());
    }
}
