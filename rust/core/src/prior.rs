//! The `hotspots` scenario (SPEC section 11): targets drawn from a few seeded
//! clusters, and the prior map that every agent knows from the start.
//!
//! Each episode draws `hotspot_clusters` centres, uniform over the free area
//! (the random stream [`Stream::Hotspots`](crate::rng::Stream::Hotspots)).
//! Each target then comes, with probability `hotspot_weight`, from one of the
//! clusters chosen uniformly: a normal draw of standard deviation
//! `hotspot_spread` around its centre, drawn again until it lands where a
//! uniform target may (inside the placement margin of the walls, outside every
//! obstacle); otherwise it is uniform over the free area as today.
//!
//! The prior of a cell is the probability that a target lies in it under that
//! distribution: the mixture of the clusters' truncated normals and the
//! uniform part, each integrated over the cell's admissible part with a
//! midpoint rule of `QUADRATURE x QUADRATURE` points and normalised over the
//! whole area, so that the map sums to 1. Without clusters the prior is flat
//! (`1 / cells` in every cell).

use rand::Rng;
use rand_distr::StandardNormal;

use crate::config::Config;
use crate::error::{CoreError, Result};
use crate::geometry::Vec2;
use crate::grid::Grid;
use crate::spawn::{free_point, ATTEMPTS, WALL_MARGIN};
use crate::world::World;

/// Midpoint-rule points per cell side used to integrate the prior.
pub const QUADRATURE: usize = 8;

/// True when a target may be placed at `p`: the box random placements draw
/// from (`WALL_MARGIN` from the walls) and outside every obstacle.
pub fn admissible(config: &Config, world: &World, p: Vec2) -> bool {
    let margin_x = WALL_MARGIN.min(0.25 * config.width);
    let margin_y = WALL_MARGIN.min(0.25 * config.height);
    p.x >= margin_x
        && p.x < config.width - margin_x
        && p.y >= margin_y
        && p.y < config.height - margin_y
        && world.is_free(p)
}

/// The cluster centres of one episode: `hotspot_clusters` free points.
pub fn cluster_centres<R: Rng>(config: &Config, world: &World, rng: &mut R) -> Result<Vec<Vec2>> {
    (0..config.hotspot_clusters)
        .map(|k| {
            free_point(config, world, rng).ok_or_else(|| {
                CoreError::config(
                    "hotspot_clusters",
                    format!("no free point found for the centre of cluster {k}"),
                    "obstacles that leave part of the area free",
                )
            })
        })
        .collect()
}

/// Target positions drawn from the clusters (a share `hotspot_weight` in
/// expectation) and uniformly over the free area (the rest).
pub fn clustered_targets<R: Rng>(
    config: &Config,
    world: &World,
    centres: &[Vec2],
    rng: &mut R,
) -> Result<Vec<Vec2>> {
    let spread = config.hotspot_spread;
    (0..config.n_targets)
        .map(|k| {
            let from_cluster = !centres.is_empty() && rng.random::<f64>() < config.hotspot_weight;
            let found = if from_cluster {
                let centre = centres[rng.random_range(0..centres.len())];
                (0..ATTEMPTS)
                    .map(|_| {
                        let dx: f64 = rng.sample(StandardNormal);
                        let dy: f64 = rng.sample(StandardNormal);
                        centre + spread * Vec2::new(dx, dy)
                    })
                    .find(|&p| admissible(config, world, p))
            } else {
                free_point(config, world, rng)
            };
            found.ok_or_else(|| {
                CoreError::config(
                    "hotspot_spread",
                    format!("no free point found for target {k} after {ATTEMPTS} draws"),
                    "a spread that reaches the free area around every cluster centre",
                )
            })
        })
        .collect()
}

/// The flat prior of `cells` cells.
pub fn flat_prior(cells: usize) -> Vec<f64> {
    vec![1.0 / cells.max(1) as f64; cells]
}

/// The probability of a target per cell for these cluster centres (flat
/// without centres). Sums to 1 up to rounding; every entry is in `[0, 1]`.
pub fn prior_map(config: &Config, world: &World, grid: &Grid, centres: &[Vec2]) -> Vec<f64> {
    let cells = grid.len();
    if centres.is_empty() {
        return flat_prior(cells);
    }
    let q = QUADRATURE;
    let inv_two_var = 0.5 / (config.hotspot_spread * config.hotspot_spread);
    // Per cell: admissible quadrature points, and each cluster's density summed over them.
    let mut uniform = vec![0.0; cells];
    let mut density = vec![0.0; cells * centres.len()];
    for cell in 0..cells {
        let (ix, iy) = ((cell % grid.nx) as f64, (cell / grid.nx) as f64);
        for a in 0..q {
            for b in 0..q {
                let p = Vec2::new(
                    (ix + (a as f64 + 0.5) / q as f64) * grid.cell_w,
                    (iy + (b as f64 + 0.5) / q as f64) * grid.cell_h,
                );
                if !admissible(config, world, p) {
                    continue;
                }
                uniform[cell] += 1.0;
                for (k, centre) in centres.iter().enumerate() {
                    density[k * cells + cell] += (-(p - centre).norm_squared() * inv_two_var).exp();
                }
            }
        }
    }
    let w = config.hotspot_weight;
    let mut prior = vec![0.0; cells];
    let total_uniform: f64 = uniform.iter().sum();
    if total_uniform > 0.0 && w < 1.0 {
        for (p, u) in prior.iter_mut().zip(&uniform) {
            *p += (1.0 - w) * u / total_uniform;
        }
    }
    let share = w / centres.len() as f64;
    for (k, centre) in centres.iter().enumerate() {
        let cluster = &density[k * cells..(k + 1) * cells];
        let total: f64 = cluster.iter().sum();
        if total > 0.0 {
            for (p, d) in prior.iter_mut().zip(cluster) {
                *p += share * d / total;
            }
        } else {
            // A spread far below the quadrature spacing: the cluster's mass
            // is in the cell of its centre.
            prior[grid.cell_of(*centre)] += share;
        }
    }
    let sum: f64 = prior.iter().sum();
    if !(sum > 0.0 && sum.is_finite()) {
        return flat_prior(cells);
    }
    prior.iter_mut().for_each(|p| *p /= sum);
    prior
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Obstacle;
    use crate::rng::{stream, Stream};

    fn hotspots() -> Config {
        Config::preset("hotspots").unwrap()
    }

    #[test]
    fn the_prior_sums_to_one_and_peaks_at_the_clusters() {
        let config = hotspots();
        let world = World::new(config.width, config.height, vec![]);
        let grid = Grid::new(config.width, config.height, config.grid[0], config.grid[1]);
        for seed in 0..20 {
            let centres =
                cluster_centres(&config, &world, &mut stream(seed, Stream::Hotspots)).unwrap();
            assert_eq!(centres.len(), 3);
            let prior = prior_map(&config, &world, &grid, &centres);
            let sum: f64 = prior.iter().sum();
            assert!((sum - 1.0).abs() < 1e-12, "{sum}");
            assert!(prior.iter().all(|&p| (0.0..=1.0).contains(&p)));
            // The most likely cell holds a centre or touches one.
            let best = (0..prior.len())
                .max_by(|&a, &b| prior[a].total_cmp(&prior[b]))
                .unwrap();
            let near = centres.iter().any(|c| {
                let d = grid.centre(best) - c;
                d.x.abs() <= 1.5 * grid.cell_w && d.y.abs() <= 1.5 * grid.cell_h
            });
            assert!(
                near,
                "seed {seed}: peak at cell {best}, centres {centres:?}"
            );
            // Far from every centre only the uniform tenth is left.
            let far = (0..prior.len())
                .filter(|&c| centres.iter().all(|k| (grid.centre(c) - k).norm() > 50.0))
                .collect::<Vec<_>>();
            for c in far {
                assert!(
                    prior[c] < 2.0 * 0.1 / 200.0,
                    "seed {seed}: cell {c} {}",
                    prior[c]
                );
            }
        }
    }

    /// Targets within three spreads of the nearest centre, and all targets, over 30 seeds
    /// of an open field.
    fn near_the_centres(config: &Config) -> (usize, usize) {
        let world = World::new(config.width, config.height, vec![]);
        let (mut within, mut total) = (0, 0);
        for seed in 0..30 {
            let centres =
                cluster_centres(config, &world, &mut stream(seed, Stream::Hotspots)).unwrap();
            let targets =
                clustered_targets(config, &world, &centres, &mut stream(seed, Stream::Targets))
                    .unwrap();
            for t in &targets {
                assert!(admissible(config, &world, *t));
                total += 1;
                let d = centres
                    .iter()
                    .map(|c| (t - c).norm())
                    .fold(f64::INFINITY, f64::min);
                within += usize::from(d <= 3.0 * config.hotspot_spread);
            }
        }
        (within, total)
    }

    #[test]
    fn targets_come_from_the_clusters() {
        let config = Config {
            hotspot_weight: 1.0,
            n_targets: 60,
            ..hotspots()
        };
        let (within, total) = near_the_centres(&config);
        // A 2-d normal lies within 3 standard deviations with probability 0.989
        // (truncation at the walls only moves draws inward).
        assert!(within as f64 > 0.97 * total as f64, "{within} of {total}");
    }

    #[test]
    fn uniform_targets_are_not_clustered() {
        // The same test fails for a weight of 0: the clusters are what it checks.
        let config = Config {
            hotspot_weight: 0.0,
            n_targets: 60,
            ..hotspots()
        };
        let (within, total) = near_the_centres(&config);
        assert!((within as f64) < 0.6 * total as f64, "{within} of {total}");
    }

    #[test]
    fn obstacles_get_no_prior_and_no_targets() {
        let config = Config {
            hotspot_clusters: 1,
            hotspot_spread: 15.0,
            hotspot_weight: 1.0,
            n_targets: 40,
            obstacles: vec![Obstacle::rect([60.0, 30.0], [90.0, 70.0])],
            ..Config::default()
        };
        let world = World::new(config.width, config.height, config.obstacles.clone());
        let grid = Grid::new(150.0, 100.0, 20, 10);
        // A centre right beside the block: half its mass falls on it.
        let centres = [Vec2::new(58.0, 50.0)];
        let prior = prior_map(&config, &world, &grid, &centres);
        assert!((prior.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        for (cell, &p) in prior.iter().enumerate() {
            let c = grid.centre(cell);
            let inside = c.x > 60.0 + 3.75 && c.x < 90.0 - 3.75 && c.y > 35.0 && c.y < 65.0;
            if inside {
                assert_eq!(p, 0.0, "cell {cell}");
            }
        }
        let targets =
            clustered_targets(&config, &world, &centres, &mut stream(1, Stream::Targets)).unwrap();
        assert!(targets.iter().all(|t| world.is_free(*t)));
    }

    #[test]
    fn without_clusters_the_prior_is_flat() {
        let config = Config::default();
        let world = World::new(150.0, 100.0, vec![]);
        let grid = Grid::new(150.0, 100.0, 20, 10);
        let prior = prior_map(&config, &world, &grid, &[]);
        assert!(prior.iter().all(|&p| p == 1.0 / 200.0));
    }

    #[test]
    fn a_tiny_spread_puts_the_mass_in_the_centres_cell() {
        let config = Config {
            hotspot_clusters: 1,
            hotspot_spread: 1e-3,
            ..Config::default()
        };
        let world = World::new(150.0, 100.0, vec![]);
        let grid = Grid::new(150.0, 100.0, 20, 10);
        let centre = Vec2::new(33.3, 44.4);
        let prior = prior_map(&config, &world, &grid, &[centre]);
        assert_eq!(prior[grid.cell_of(centre)], 1.0);
    }
}
