//! `render_rgb`: an `H x W x 3` picture of the global uncertainty map (tinted
//! by the prior map with `render_prior`), obstacles, moving targets' recent
//! tracks, targets shaded by strength, sensor circles and agents with their
//! heading.
//! Drawn directly into a byte buffer: no drawing library, a few microseconds.

use crate::dynamics::Pose;
use crate::geometry::Vec2;
use crate::grid::Grid;
use crate::sim::Simulator;
use crate::uncertainty::eta;

/// A colour: red, green, blue.
pub type Rgb = [u8; 3];

/// A cell of uncertainty `eta = 0` (just scanned).
pub const SCANNED: Rgb = [34, 60, 110];
/// A cell of uncertainty `eta = 1` (never scanned, or long ago).
pub const UNCERTAIN: Rgb = [236, 232, 214];
pub const OBSTACLE: Rgb = [70, 70, 74];
/// The sensor circles.
pub const SENSOR: Rgb = [255, 255, 255];
/// The agents' heading markers.
pub const HEADING: Rgb = [250, 250, 250];
/// A target of strength 0 (just seen) ...
pub const TARGET_FRESH: Rgb = [255, 196, 0];
/// ... and of strength 1.
pub const TARGET_STRONG: Rgb = [214, 24, 40];
/// The guessed branches of the neighbours of an agent on the planner.
pub const GUESS: Rgb = [150, 150, 150];
/// The prior map's tint (`render_prior`): the likeliest cell gets `PRIOR_MIX` of it.
pub const PRIOR: Rgb = [150, 40, 170];
pub const PRIOR_MIX: f64 = 0.65;
/// The tracks of moving targets.
pub const TRACK: Rgb = [255, 140, 0];
/// Agent colours: agent `i` has `PALETTE[i % 8]` (its body and its chosen plan).
pub const PALETTE: [Rgb; 8] = [
    [230, 85, 13],
    [49, 163, 84],
    [117, 107, 177],
    [214, 39, 140],
    [23, 190, 207],
    [188, 189, 34],
    [140, 86, 75],
    [31, 119, 180],
];

/// Metres: the radius of an agent's body, the length of its heading marker
/// (from its centre) and half the side of a target's square.
pub const AGENT_RADIUS: f64 = 2.0;
pub const HEADING_LENGTH: f64 = 4.5;
pub const TARGET_HALF_SIZE: f64 = 1.5;

/// The colour `s` of the way from `a` to `b`: `s` is clamped to `[0, 1]` and
/// each channel rounded to the nearest integer, halves away from zero.
fn lerp(a: Rgb, b: Rgb, s: f64) -> Rgb {
    let s = s.clamp(0.0, 1.0);
    std::array::from_fn(|k| (a[k] as f64 + (b[k] as f64 - a[k] as f64) * s).round() as u8)
}

/// The colour of a map cell of uncertainty `eta` (without the prior's tint):
/// from `SCANNED` at 0 to `UNCERTAIN` at 1, `eta` clamped to `[0, 1]`.
pub fn eta_colour(eta: f64) -> Rgb {
    lerp(SCANNED, UNCERTAIN, eta)
}

/// The colour of a target of strength `strength`: from `TARGET_FRESH` at 0 to
/// `TARGET_STRONG` at 1, `strength` clamped to `[0, 1]`.
pub fn target_colour(strength: f64) -> Rgb {
    lerp(TARGET_FRESH, TARGET_STRONG, strength)
}

/// A picture of the area, `ppm` pixels per metre, row 0 at the top (y = height).
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    ppm: f64,
    height_m: f64,
    pub pixels: Vec<u8>,
}

impl Canvas {
    pub fn new(width_m: f64, height_m: f64, ppm: f64) -> Self {
        let width = ((width_m * ppm).round() as usize).max(1);
        let height = ((height_m * ppm).round() as usize).max(1);
        Canvas {
            width,
            height,
            ppm,
            height_m,
            pixels: vec![0; width * height * 3],
        }
    }

    fn put(&mut self, px: i64, py: i64, color: Rgb) {
        if px >= 0 && py >= 0 && (px as usize) < self.width && (py as usize) < self.height {
            let at = (py as usize * self.width + px as usize) * 3;
            self.pixels[at..at + 3].copy_from_slice(&color);
        }
    }

    fn to_px(&self, p: Vec2) -> (f64, f64) {
        (p.x * self.ppm, (self.height_m - p.y) * self.ppm)
    }

    fn to_world(&self, px: usize, py: usize) -> Vec2 {
        Vec2::new(
            (px as f64 + 0.5) / self.ppm,
            self.height_m - (py as f64 + 0.5) / self.ppm,
        )
    }

    /// Colours every pixel of the world box `[lo, hi]` whose centre satisfies `inside`.
    fn fill_where(&mut self, lo: Vec2, hi: Vec2, color: Rgb, inside: impl Fn(Vec2) -> bool) {
        let (x0, y1) = self.to_px(lo);
        let (x1, y0) = self.to_px(hi);
        let clamp_x = |v: f64| (v.floor().max(0.0) as usize).min(self.width);
        let clamp_y = |v: f64| (v.floor().max(0.0) as usize).min(self.height);
        let (x0, x1, y0, y1) = (
            clamp_x(x0),
            clamp_x(x1 + 1.0),
            clamp_y(y0),
            clamp_y(y1 + 1.0),
        );
        for py in y0..y1 {
            for px in x0..x1 {
                if inside(self.to_world(px, py)) {
                    self.put(px as i64, py as i64, color);
                }
            }
        }
    }

    /// Colours every pixel by the grid cell holding its centre: one cell
    /// lookup per row and per column, not per pixel.
    fn fill_cells(&mut self, grid: &Grid, color_of: impl Fn(usize) -> Rgb) {
        let colors: Vec<Rgb> = (0..grid.len()).map(color_of).collect();
        let columns: Vec<usize> = (0..self.width)
            .map(|px| grid.cell_of(self.to_world(px, 0)) % grid.nx)
            .collect();
        for py in 0..self.height {
            let row = grid.cell_of(self.to_world(0, py)) / grid.nx * grid.nx;
            let line = &mut self.pixels[py * self.width * 3..(py + 1) * self.width * 3];
            for (pixel, &ix) in line.chunks_exact_mut(3).zip(&columns) {
                pixel.copy_from_slice(&colors[row + ix]);
            }
        }
    }

    fn fill_disc(&mut self, centre: Vec2, radius: f64, color: Rgb) {
        let r = Vec2::new(radius, radius);
        self.fill_where(centre - r, centre + r, color, |p| {
            (p - centre).norm() <= radius
        });
    }

    /// The outline of a circle: where it crosses the middle of each pixel row
    /// and column of the picture, so the cost is that of the picture's size
    /// whatever the radius, and nothing outside the picture is visited.
    fn circle(&mut self, centre: Vec2, radius: f64, color: Rgb) {
        let (cx, cy) = self.to_px(centre);
        let r = radius * self.ppm;
        if !(cx.is_finite() && cy.is_finite() && r.is_finite() && r >= 0.0) {
            return;
        }
        let span = |c: f64, count: usize| {
            let lo = (c - r).floor().max(0.0);
            let hi = (c + r).floor().min(count as f64 - 1.0);
            (lo as usize, hi as usize, lo <= hi)
        };
        let (y0, y1, rows) = span(cy, self.height);
        for py in (y0..=y1).filter(|_| rows) {
            let dy = py as f64 + 0.5 - cy;
            let dx = (r * r - dy * dy).max(0.0).sqrt();
            for x in [cx - dx, cx + dx] {
                self.put(x.floor() as i64, py as i64, color);
            }
        }
        let (x0, x1, cols) = span(cx, self.width);
        for px in (x0..=x1).filter(|_| cols) {
            let dx = px as f64 + 0.5 - cx;
            let dy = (r * r - dx * dx).max(0.0).sqrt();
            for y in [cy - dy, cy + dy] {
                self.put(px as i64, y.floor() as i64, color);
            }
        }
    }

    /// A straight line, clipped to the picture first (Liang-Barsky), so a
    /// far-away end point costs no more than one inside.
    fn line(&mut self, a: Vec2, b: Vec2, color: Rgb) {
        let (ax, ay) = self.to_px(a);
        let (bx, by) = self.to_px(b);
        let Some(((ax, ay), (bx, by))) = clip_segment(
            (ax, ay),
            (bx, by),
            (-1.0, self.width as f64 + 1.0),
            (-1.0, self.height as f64 + 1.0),
        ) else {
            return;
        };
        let steps = (bx - ax).abs().max((by - ay).abs()).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let s = k as f64 / steps as f64;
            self.put(
                (ax + (bx - ax) * s).floor() as i64,
                (ay + (by - ay) * s).floor() as i64,
                color,
            );
        }
    }

    fn polyline(&mut self, states: &[Pose], color: Rgb) {
        for pair in states.windows(2) {
            self.line(pair[0].position(), pair[1].position(), color);
        }
    }
}

/// The part of segment `a`-`b` inside the box `x in xs, y in ys`, `None` when
/// none is (or a coordinate is not finite).
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    xs: (f64, f64),
    ys: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
        return None;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    if !(dx.is_finite() && dy.is_finite()) {
        return None;
    }
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    // Each side: p t <= q keeps the point inside.
    for (p, q) in [
        (-dx, a.0 - xs.0),
        (dx, xs.1 - a.0),
        (-dy, a.1 - ys.0),
        (dy, ys.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else {
            t1 = t1.min(q / p);
        }
    }
    let at = |t: f64| (a.0 + t * dx, a.1 + t * dy);
    (t0 <= t1).then_some((at(t0), at(t1)))
}

/// The picture of the current state: uncertainty heat map, obstacles,
/// targets, the plans of agents on the IDC planner (chosen branch in the
/// agent's colour, guessed neighbour branches in grey), sensor circles, agents.
pub fn render(sim: &Simulator) -> Canvas {
    let c = sim.config();
    let mut canvas = Canvas::new(c.width, c.height, c.pixels_per_meter);
    let grid = sim.grid();
    let t = sim.time();
    let map = sim.global_map();
    let prior = sim.prior();
    let top = prior.iter().copied().fold(0.0, f64::max);
    let tint = c.render_prior && top > 0.0 && prior.len() == grid.len();
    canvas.fill_cells(grid, |cell| {
        let base = eta_colour(eta(t, map.last_scan[cell], c.tau));
        if tint {
            lerp(base, PRIOR, PRIOR_MIX * prior[cell] / top)
        } else {
            base
        }
    });
    for obstacle in &sim.world().obstacles {
        let (centre, radius) = obstacle.bounding_circle();
        let r = Vec2::new(radius, radius);
        canvas.fill_where(centre - r, centre + r, OBSTACLE, |p| obstacle.contains(p));
    }
    if let Some(motion) = sim.target_motion() {
        for trail in &motion.trails {
            for pair in trail.windows(2) {
                canvas.line(pair[0], pair[1], TRACK);
            }
        }
    }
    for (k, target) in sim.targets().iter().enumerate() {
        let color = target_colour(sim.target_strength(k));
        let h = Vec2::new(TARGET_HALF_SIZE, TARGET_HALF_SIZE);
        canvas.fill_where(target - h, target + h, color, |_| true);
    }
    for i in (0..sim.poses().len()).filter(|&i| sim.is_planning(i)) {
        if let Some(plan) = sim.last_plan(i) {
            for guess in &plan.guesses {
                canvas.polyline(guess, GUESS);
            }
            canvas.polyline(&plan.chosen, PALETTE[i % PALETTE.len()]);
        }
    }
    for (i, pose) in sim.poses().iter().enumerate() {
        let p = pose.position();
        canvas.circle(p, c.sensor_radius, SENSOR);
        canvas.fill_disc(p, AGENT_RADIUS, PALETTE[i % PALETTE.len()]);
        let tip = p + HEADING_LENGTH * Vec2::new(pose.theta.cos(), pose.theta.sin());
        canvas.line(p, tip, HEADING);
    }
    canvas
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn picture_size_and_colours() {
        let config = Config {
            n_targets: 0,
            ..Config::default()
        };
        let mut sim = Simulator::new(config).unwrap();
        sim.reset(1).unwrap();
        let canvas = render(&sim);
        assert_eq!((canvas.width, canvas.height), (600, 400));
        assert_eq!(canvas.pixels.len(), 600 * 400 * 3);
        // The body, 1 m behind the centre (the heading marker starts at it), has
        // the agent's palette colour.
        let p = sim.poses()[0];
        let (x, y) = (p.x - p.theta.cos(), p.y - p.theta.sin());
        let (px, py) = ((x * 4.0) as usize, ((100.0 - y) * 4.0) as usize);
        let at = (py * 600 + px) * 3;
        assert_eq!(&canvas.pixels[at..at + 3], &PALETTE[0]);
        // A far corner cell, never scanned, is drawn as fully uncertain.
        let far = sim
            .poses()
            .iter()
            .all(|q| (q.position() - Vec2::new(1.0, 99.0)).norm() > 30.0);
        if far {
            assert_eq!(&canvas.pixels[..3], &UNCERTAIN);
        }
    }

    #[test]
    fn ramp_colours_are_clamped_and_rounded() {
        assert_eq!(eta_colour(0.0), SCANNED);
        assert_eq!(eta_colour(1.0), UNCERTAIN);
        assert_eq!(eta_colour(-3.0), SCANNED);
        assert_eq!(eta_colour(f64::INFINITY), UNCERTAIN);
        // Halfway: 34 + 202 / 2, 60 + 172 / 2, 110 + 104 / 2.
        assert_eq!(eta_colour(0.5), [135, 146, 162]);
        // Rounded, not truncated: 34 + 202 * 0.3 = 94.6.
        assert_eq!(eta_colour(0.3)[0], 95);
        assert_eq!(target_colour(0.0), TARGET_FRESH);
        assert_eq!(target_colour(1.0), TARGET_STRONG);
        assert_eq!(target_colour(2.0), TARGET_STRONG);
    }

    #[test]
    fn segments_are_clipped_to_the_box() {
        let (xs, ys) = ((0.0, 10.0), (0.0, 5.0));
        assert_eq!(
            clip_segment((2.0, 1.0), (4.0, 3.0), xs, ys),
            Some(((2.0, 1.0), (4.0, 3.0)))
        );
        // A far end point: only the part inside remains, so drawing it costs
        // the box's size, not the distance.
        assert_eq!(
            clip_segment((1.0, 1.0), (1.0, 1e9), xs, ys),
            Some(((1.0, 1.0), (1.0, 5.0)))
        );
        let ((x0, y0), (x1, y1)) = clip_segment((-1e12, 2.0), (1e12, 2.0), xs, ys).unwrap();
        assert!(x0 >= -1e-3 && x1 <= 10.0 + 1e-3 && y0 == 2.0 && y1 == 2.0);
        assert_eq!(clip_segment((20.0, 1.0), (30.0, 1.0), xs, ys), None);
        assert_eq!(clip_segment((1.0, 1.0), (f64::NAN, 1.0), xs, ys), None);
        assert_eq!(clip_segment((-1e308, 1.0), (1e308, 1.0), xs, ys), None);
    }

    #[test]
    fn circles_are_drawn_on_their_radius_whatever_its_size() {
        let mut canvas = Canvas::new(100.0, 100.0, 1.0);
        let red = [255, 0, 0];
        canvas.circle(Vec2::new(50.0, 50.0), 20.0, red);
        let is_red = |c: &Canvas, px: i64, py: i64| {
            let at = (py as usize * c.width + px as usize) * 3;
            c.pixels[at..at + 3] == red
        };
        let mut drawn = 0;
        for py in 1..canvas.height as i64 - 1 {
            for px in 1..canvas.width as i64 - 1 {
                if !is_red(&canvas, px, py) {
                    continue;
                }
                drawn += 1;
                let p = canvas.to_world(px as usize, py as usize);
                let r = (p - Vec2::new(50.0, 50.0)).norm();
                assert!((r - 20.0).abs() < 1.5, "pixel ({px}, {py}) at {r}");
                // No gaps: each outline pixel touches two others.
                let neighbours = (-1..=1)
                    .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                    .filter(|&(dx, dy)| (dx, dy) != (0, 0) && is_red(&canvas, px + dx, py + dy))
                    .count();
                assert!(neighbours >= 2, "pixel ({px}, {py}) is an end");
            }
        }
        // An 8-connected digital circle has about 4 sqrt(2) r pixels.
        assert!((100..200).contains(&drawn), "{drawn}");
        // A circle far larger than the picture: only its part inside is visited.
        let mut canvas = Canvas::new(100.0, 100.0, 1.0);
        canvas.circle(Vec2::new(50.0, 50.0), 1e12, red);
        canvas.circle(Vec2::new(50.0, -1e7 + 60.0), 1e7, red);
        assert!(canvas.pixels.chunks(3).any(|p| p == red));
    }
}
