//! The obstacles of an episode (SPEC section 11): the config's own
//! `obstacles`, and with `clutter_count` above zero (the `cluttered` preset)
//! a field of circles, axis-aligned rectangles and convex polygons generated
//! anew for every episode from its seed alone (the [`Stream::Layout`] stream,
//! so no other stream shifts).
//!
//! The generator (version 1, `clutter_version`):
//! 1. draws the count uniformly from `clutter_count = [min, max]`;
//! 2. draws each obstacle: its shape by the weights `clutter_shapes`
//!    (circle, rectangle, polygon), its size `s` uniformly from `clutter_size`
//!    (a circle's diameter, a rectangle's longer side, the diameter of the
//!    circle a polygon is inscribed in), and its centre uniformly where the
//!    shape keeps `clutter_gap` from the walls. A rectangle's shorter side is
//!    `s` times a uniform draw from `[0.5, 1]`, either side along x; a polygon
//!    has 3 to 6 vertices on its circle, evenly spaced in angle with each
//!    jittered by up to 35 % of the spacing, the whole turned at random;
//! 3. keeps an obstacle only when it lies at least `clutter_gap` from the
//!    walls, from every obstacle kept so far (the config's included) and from
//!    the start positions of `spawn = "edge"` or `"explicit"`; otherwise it
//!    draws again, up to [`PLACEMENT_TRIES`] times;
//! 4. checks that the free space is connected ([`is_connected`]).
//!
//! A layout that fails step 3 or 4 is drawn again whole, from where the
//! stream is, up to [`LAYOUT_ATTEMPTS`] times; then `reset` fails with an
//! error naming `clutter_count`.
//!
//! Why `clutter_gap` must be at least the turning diameter `2 L / tan(phi_max)`
//! (validated, capped at a quarter of the smaller side as for random starts):
//! a car turns round in any passage that wide, so no gap between obstacles is
//! a dead end for a car without reverse. Convex obstacles kept that far apart
//! and from the walls cannot enclose a region, and the check of step 4
//! confirms that the car's centre can pass every gap. It works on square
//! cells of side `h = clutter_gap / 8`, at most [`CELL`] m (larger on areas
//! that would need more than [`MAX_CELLS`] cells): a cell is open when its
//! centre's clearance is at least `clutter_gap / 2 - 2 h` (a quarter of the
//! gap; when that is not positive, above 0), and the open cells must form one
//! 4-connected region. Between two obstacles `clutter_gap` apart the open
//! band is `4 h` wide, so only obstacles of the config that are closer than
//! the gap can fail the check.

use rand::Rng;
use std::f64::consts::TAU;

use crate::config::{Config, SpawnMode};
use crate::dynamics::turning_radius;
use crate::error::{CoreError, Result};
use crate::geometry::{Obstacle, Vec2};
use crate::rng::{stream, Stream};
use crate::world::World;

/// The generator versions `clutter_version` accepts.
pub const VERSIONS: [usize; 1] = [1];
/// Draws of one obstacle before the layout is drawn again.
pub const PLACEMENT_TRIES: usize = 400;
/// Whole layouts drawn before `reset` gives up.
pub const LAYOUT_ATTEMPTS: usize = 20;
/// Largest side of the connectivity check's cells, m (an eighth of the gap
/// when that is smaller).
pub const CELL: f64 = 1.0;
/// Most cells of the connectivity check (larger areas get larger cells).
pub const MAX_CELLS: usize = 1 << 18;
/// A polygon's vertices: 3 to this many.
const MAX_POLYGON_VERTICES: usize = 6;
/// Jitter of a polygon vertex's angle, as a share of the even spacing.
const VERTEX_JITTER: f64 = 0.35;

/// Obstacles as JSON in the config's format (a list of tagged dicts).
pub fn obstacles_to_json(obstacles: &[Obstacle]) -> String {
    serde_json::to_string(obstacles).expect("obstacles always serialise")
}

/// Reads [`obstacles_to_json`] back, each obstacle validated; the error names
/// the first problem.
pub fn obstacles_from_json(text: &str) -> Result<Vec<Obstacle>> {
    let obstacles: Vec<Obstacle> = serde_json::from_str(text).map_err(|e| {
        CoreError::ConfigParse(format!(
            "obstacles: expected a JSON list of obstacles in the config's format: {e}"
        ))
    })?;
    for (k, o) in obstacles.iter().enumerate() {
        o.validate().map_err(|why| {
            CoreError::config(
                format!("obstacles[{k}]"),
                why,
                "a circle with finite centre and radius > 0, or a convex polygon of >= 3 finite vertices (rect: min < max)",
            )
        })?;
    }
    Ok(obstacles)
}

/// True when the config generates obstacles per episode.
pub fn is_generated(config: &Config) -> bool {
    config.clutter_count[1] > 0
}

/// The gap that `clutter_gap` must reach: the car's turning diameter, at most
/// a quarter of the smaller side of the area (the room random starts ask for).
pub fn min_gap(config: &Config) -> f64 {
    let diameter = 2.0 * turning_radius(config.phi_max, config.wheelbase);
    diameter.min(0.25 * config.width.min(config.height))
}

/// The obstacles of the episode of `seed`: the config's, followed by the
/// generated ones when [`is_generated`].
pub fn episode_obstacles(config: &Config, seed: u64) -> Result<Vec<Obstacle>> {
    if !is_generated(config) {
        return Ok(config.obstacles.clone());
    }
    generate(config, &mut stream(seed, Stream::Layout))
}

/// Draws layouts from `rng` until one passes (see the module docs).
pub fn generate<R: Rng>(config: &Config, rng: &mut R) -> Result<Vec<Obstacle>> {
    let starts = known_starts(config);
    for _ in 0..LAYOUT_ATTEMPTS {
        let Some(obstacles) = draw_layout(config, &starts, rng) else {
            continue;
        };
        let world = World::new(config.width, config.height, obstacles);
        if is_connected(&world, config.clutter_gap) {
            return Ok(world.obstacles);
        }
    }
    Err(CoreError::config(
        "clutter_count",
        format!("{:?}", config.clutter_count),
        format!(
            "a count of obstacles of clutter_size {:?} m that fits the {} x {} m area at clutter_gap = {} m from each other, the walls and the config's obstacles, leaving the free space connected ({LAYOUT_ATTEMPTS} layouts of {PLACEMENT_TRIES} draws per obstacle tried; lower clutter_count, clutter_size or clutter_gap)",
            config.clutter_size, config.width, config.height, config.clutter_gap
        ),
    ))
}

/// The start positions known before the layout (edge and explicit spawns).
fn known_starts(config: &Config) -> Vec<Vec2> {
    match config.spawn {
        SpawnMode::Random => Vec::new(),
        SpawnMode::Edge => {
            let gap = config.width / (config.n_agents + 1) as f64;
            (0..config.n_agents)
                .map(|i| Vec2::new(gap * (i + 1) as f64, crate::spawn::WALL_MARGIN))
                .collect()
        }
        SpawnMode::Explicit => config
            .start_poses
            .iter()
            .map(|p| Vec2::new(p[0], p[1]))
            .collect(),
    }
}

/// One layout, or `None` when an obstacle found no place.
fn draw_layout<R: Rng>(config: &Config, starts: &[Vec2], rng: &mut R) -> Option<Vec<Obstacle>> {
    let [low, high] = config.clutter_count;
    let count = rng.random_range(low..=high);
    let mut obstacles = config.obstacles.clone();
    for _ in 0..count {
        let placed = (0..PLACEMENT_TRIES).find_map(|_| {
            let candidate = draw_obstacle(config, rng);
            fits(config, &candidate, &obstacles, starts).then_some(candidate)
        })?;
        obstacles.push(placed);
    }
    Some(obstacles)
}

/// True when `candidate` keeps the gap from the walls, `others` and `starts`.
fn fits(config: &Config, candidate: &Obstacle, others: &[Obstacle], starts: &[Vec2]) -> bool {
    let gap = config.clutter_gap;
    candidate.validate().is_ok()
        && wall_distance(candidate, config.width, config.height) >= gap
        && starts.iter().all(|&p| candidate.distance(p) >= gap)
        && others.iter().all(|o| {
            // The bounding circles hold the shapes: far apart, no exact test.
            let ((c1, r1), (c2, r2)) = (candidate.bounding_circle(), o.bounding_circle());
            (c1 - c2).norm() - r1 - r2 > gap + 1e-6 || separation(candidate, o) >= gap
        })
}

/// One obstacle drawn as the module docs say.
fn draw_obstacle<R: Rng>(config: &Config, rng: &mut R) -> Obstacle {
    let [circle, rect, _] = config.clutter_shapes;
    let total: f64 = config.clutter_shapes.iter().sum();
    let pick = rng.random::<f64>() * total;
    let [s_low, s_high] = config.clutter_size;
    let size = rng.random_range(s_low..=s_high);
    let gap = config.clutter_gap;
    // A centre from which every shape of this size keeps the gap from the walls.
    let reach = gap + 0.5 * size;
    let x = rng.random_range(reach..=(config.width - reach).max(reach));
    let y = rng.random_range(reach..=(config.height - reach).max(reach));
    if pick < circle {
        return Obstacle::circle([x, y], 0.5 * size);
    }
    if pick < circle + rect {
        let short = size * rng.random_range(0.5..=1.0);
        let (w, h) = if rng.random::<bool>() {
            (size, short)
        } else {
            (short, size)
        };
        return Obstacle::rect([x - 0.5 * w, y - 0.5 * h], [x + 0.5 * w, y + 0.5 * h]);
    }
    let k = rng.random_range(3..=MAX_POLYGON_VERTICES);
    let turn = rng.random_range(0.0..TAU);
    let spacing = TAU / k as f64;
    let vertices = (0..k)
        .map(|j| {
            let jitter = rng.random_range(-VERTEX_JITTER..=VERTEX_JITTER);
            let angle = turn + (j as f64 + jitter) * spacing;
            let (sin, cos) = angle.sin_cos();
            [x + 0.5 * size * cos, y + 0.5 * size * sin]
        })
        .collect();
    Obstacle::polygon(vertices)
}

/// The shape as the separation test sees it.
enum Shape {
    Circle(Vec2, f64),
    Polygon(Vec<Vec2>),
}

fn shape(o: &Obstacle) -> Shape {
    match o {
        Obstacle::Circle { center, radius } => {
            Shape::Circle(Vec2::new(center[0], center[1]), *radius)
        }
        other => Shape::Polygon(
            other
                .outline(0)
                .iter()
                .map(|v| Vec2::new(v[0], v[1]))
                .collect(),
        ),
    }
}

/// Distance from the obstacle to the nearest wall of a `width x height`
/// area (negative when it crosses one).
pub fn wall_distance(o: &Obstacle, width: f64, height: f64) -> f64 {
    let to_walls = |p: Vec2, r: f64| {
        (p.x - r)
            .min(width - p.x - r)
            .min(p.y - r)
            .min(height - p.y - r)
    };
    match shape(o) {
        Shape::Circle(c, r) => to_walls(c, r),
        Shape::Polygon(vs) => vs
            .iter()
            .map(|&v| to_walls(v, 0.0))
            .fold(f64::INFINITY, f64::min),
    }
}

/// The distance between two obstacles (convex shapes), 0 when they touch or
/// overlap.
pub fn separation(a: &Obstacle, b: &Obstacle) -> f64 {
    match (shape(a), shape(b)) {
        (Shape::Circle(c1, r1), Shape::Circle(c2, r2)) => ((c1 - c2).norm() - r1 - r2).max(0.0),
        (Shape::Circle(c, r), Shape::Polygon(_)) => (b.distance(c) - r).max(0.0),
        (Shape::Polygon(_), Shape::Circle(c, r)) => (a.distance(c) - r).max(0.0),
        (Shape::Polygon(p), Shape::Polygon(q)) => {
            if !separated(&p, &q) {
                return 0.0;
            }
            // Disjoint convex polygons: the nearest points include a vertex of one.
            let near_a = p.iter().map(|&v| b.distance(v));
            let near_b = q.iter().map(|&v| a.distance(v));
            near_a.chain(near_b).fold(f64::INFINITY, f64::min)
        }
    }
}

/// True when an edge normal of either convex polygon separates them strictly.
fn separated(p: &[Vec2], q: &[Vec2]) -> bool {
    let axes = |vs: &[Vec2]| -> Vec<Vec2> {
        let n = vs.len();
        (0..n)
            .map(|k| {
                let e = vs[(k + 1) % n] - vs[k];
                Vec2::new(-e.y, e.x)
            })
            .collect()
    };
    let span = |vs: &[Vec2], axis: Vec2| {
        vs.iter()
            .map(|v| v.dot(&axis))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                (lo.min(d), hi.max(d))
            })
    };
    axes(p).into_iter().chain(axes(q)).any(|axis| {
        let (p_lo, p_hi) = span(p, axis);
        let (q_lo, q_hi) = span(q, axis);
        p_hi < q_lo || q_hi < p_lo
    })
}

/// The side of the connectivity check's cells for passages `gap` wide over
/// a `width x height` area: an eighth of the gap, at most [`CELL`], and no
/// smaller than [`MAX_CELLS`] cells allow.
pub fn cell_side(width: f64, height: f64, gap: f64) -> f64 {
    (0.125 * gap)
        .min(CELL)
        .max((width * height / MAX_CELLS as f64).sqrt())
}

/// The connectivity check's cells, row-major from the bottom-left one, and
/// `(nx, ny)`: open when the centre's clearance is at least
/// `gap / 2 - 2 h` (above 0 when that is not positive).
pub fn open_cells(world: &World, gap: f64) -> (Vec<bool>, usize, usize) {
    let h = cell_side(world.width, world.height, gap);
    let nx = ((world.width / h).ceil() as usize).max(1);
    let ny = ((world.height / h).ceil() as usize).max(1);
    let (sx, sy) = (world.width / nx as f64, world.height / ny as f64);
    let need = 0.5 * gap - 2.0 * h;
    // Open: clearance >= need (> 0 when need is not positive), the walls
    // first, then each obstacle over the cells near enough to matter.
    let blocked = |d: f64| if need > 0.0 { d < need } else { d <= 0.0 };
    let centre = |i: usize, j: usize| Vec2::new((i as f64 + 0.5) * sx, (j as f64 + 0.5) * sy);
    let mut open: Vec<bool> = (0..nx * ny)
        .map(|c| {
            let p = centre(c % nx, c / nx);
            let walls = p.x.min(world.width - p.x).min(p.y).min(world.height - p.y);
            !blocked(walls)
        })
        .collect();
    let cell_range = |lo: f64, hi: f64, side: f64, n: usize| {
        let first = ((lo / side - 0.5).floor().max(0.0) as usize).min(n);
        let last = ((hi / side - 0.5).ceil().max(0.0) as usize).min(n - 1);
        first..=last
    };
    for o in &world.obstacles {
        let (c, r) = o.bounding_circle();
        let reach = r + need.max(0.0) + h;
        for j in cell_range(c.y - reach, c.y + reach, sy, ny) {
            for i in cell_range(c.x - reach, c.x + reach, sx, nx) {
                let cell = j * nx + i;
                if open[cell] && blocked(o.distance(centre(i, j))) {
                    open[cell] = false;
                }
            }
        }
    }
    (open, nx, ny)
}

/// True when the free space of `world` is one region for a car that needs
/// passages `gap` wide (see the module docs for the grid and the rule).
pub fn is_connected(world: &World, gap: f64) -> bool {
    let (open, nx, ny) = open_cells(world, gap);
    let Some(first) = open.iter().position(|&o| o) else {
        return false;
    };
    let mut seen = vec![false; nx * ny];
    seen[first] = true;
    let mut stack = vec![first];
    let mut reached = 0usize;
    while let Some(c) = stack.pop() {
        reached += 1;
        let (i, j) = (c % nx, c / nx);
        let neighbours = [
            (i > 0).then(|| c - 1),
            (i + 1 < nx).then(|| c + 1),
            (j > 0).then(|| c - nx),
            (j + 1 < ny).then(|| c + nx),
        ];
        for d in neighbours.into_iter().flatten() {
            if open[d] && !seen[d] {
                seen[d] = true;
                stack.push(d);
            }
        }
    }
    reached == open.iter().filter(|&&o| o).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cluttered() -> Config {
        Config::preset("cluttered").unwrap()
    }

    #[test]
    fn separation_of_shapes() {
        let c1 = Obstacle::circle([0.0, 0.0], 1.0);
        let c2 = Obstacle::circle([5.0, 0.0], 2.0);
        assert_eq!(separation(&c1, &c2), 2.0);
        let r = Obstacle::rect([3.0, -1.0], [4.0, 1.0]);
        assert_eq!(separation(&c1, &r), 2.0);
        assert_eq!(separation(&r, &c1), 2.0);
        let tri = Obstacle::polygon(vec![[6.0, 0.0], [8.0, -1.0], [8.0, 1.0]]);
        assert_eq!(separation(&r, &tri), 2.0);
        assert_eq!(separation(&tri, &r), 2.0);
        // Crossing without a vertex of either inside the other (a plus sign).
        let wide = Obstacle::rect([-3.0, -1.0], [3.0, 1.0]);
        let tall = Obstacle::rect([-1.0, -3.0], [1.0, 3.0]);
        assert_eq!(separation(&wide, &tall), 0.0);
        assert_eq!(separation(&c1, &wide), 0.0);
        // Diagonal neighbours: the nearest points are two corners.
        let a = Obstacle::rect([0.0, 0.0], [1.0, 1.0]);
        let b = Obstacle::rect([4.0, 5.0], [6.0, 6.0]);
        assert_eq!(separation(&a, &b), 5.0);
    }

    #[test]
    fn walls_distance() {
        assert_eq!(
            wall_distance(&Obstacle::circle([10.0, 50.0], 4.0), 150.0, 100.0),
            6.0
        );
        assert_eq!(
            wall_distance(&Obstacle::rect([20.0, 3.0], [30.0, 8.0]), 150.0, 100.0),
            3.0
        );
    }

    #[test]
    fn open_cells_are_those_with_the_clearance() {
        // The cells near each obstacle are tested against it alone: the
        // same cells as testing every centre's clearance.
        for seed in 0..2 {
            let config = cluttered();
            let world = World::new(150.0, 100.0, episode_obstacles(&config, seed).unwrap());
            for gap in [8.0, 3.0] {
                let (open, nx, ny) = open_cells(&world, gap);
                let h = cell_side(150.0, 100.0, gap);
                let need = 0.5 * gap - 2.0 * h;
                let (sx, sy) = (150.0 / nx as f64, 100.0 / ny as f64);
                for (c, &o) in open.iter().enumerate() {
                    let p = Vec2::new(((c % nx) as f64 + 0.5) * sx, ((c / nx) as f64 + 0.5) * sy);
                    let clearance = world.clearance(p);
                    let want = if need > 0.0 {
                        clearance >= need
                    } else {
                        clearance > 0.0
                    };
                    assert_eq!(o, want, "seed {seed} gap {gap} at {p:?}");
                }
            }
        }
    }

    #[test]
    fn a_wall_of_obstacles_disconnects_and_a_gap_reconnects() {
        // A band across the area closes it; one gap of 10 m opens it for a
        // car that needs 8 m, and not for one that needs 16 m.
        let closed = World::new(
            100.0,
            100.0,
            vec![Obstacle::rect([-1.0, 45.0], [101.0, 55.0])],
        );
        assert!(!is_connected(&closed, 8.0));
        let gapped = World::new(
            100.0,
            100.0,
            vec![
                Obstacle::rect([-1.0, 45.0], [45.0, 55.0]),
                Obstacle::rect([55.0, 45.0], [101.0, 55.0]),
            ],
        );
        assert!(is_connected(&gapped, 8.0));
        assert!(!is_connected(&gapped, 16.0));
        assert!(is_connected(&World::new(100.0, 100.0, vec![]), 8.0));
    }

    #[test]
    fn layouts_keep_the_gap_and_depend_on_the_seed_alone() {
        let config = cluttered();
        let a = episode_obstacles(&config, 4).unwrap();
        assert_eq!(a, episode_obstacles(&config, 4).unwrap());
        assert_ne!(a, episode_obstacles(&config, 5).unwrap());
        let [low, high] = config.clutter_count;
        assert!((low..=high).contains(&a.len()), "{}", a.len());
        for (k, o) in a.iter().enumerate() {
            o.validate().unwrap();
            assert!(wall_distance(o, config.width, config.height) >= config.clutter_gap);
            for other in &a[k + 1..] {
                assert!(separation(o, other) >= config.clutter_gap);
            }
        }
    }

    #[test]
    fn no_clutter_is_the_configs_obstacles() {
        let config = Config::preset("obstacles").unwrap();
        assert!(!is_generated(&config));
        assert_eq!(episode_obstacles(&config, 9).unwrap(), config.obstacles);
    }

    #[test]
    fn an_impossible_layout_is_an_error_naming_the_count() {
        let config = Config {
            clutter_count: [60, 60],
            clutter_size: [20.0, 20.0],
            ..cluttered()
        };
        let err = episode_obstacles(&config, 1).unwrap_err();
        assert!(err.to_string().contains("clutter_count"), "{err}");
    }
}
