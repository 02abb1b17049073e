//! Per-agent observations and the global state, as flat float32 vectors with a
//! documented layout (SPEC section 7). All parts are normalised:
//!
//! | part | length | content |
//! |---|---|---|
//! | `own_pose` | 6 | `x / W`, `y / H`, `cos theta`, `sin theta`, `v / v_max` (negative reversing, with `v_min < 0`), `phi / phi_max` (last controls) |
//! | `own_map` | `nx * ny` | `eta` of each cell of the agent's own map `U_i`, row-major from the bottom-left cell |
//! | `neighbors` | `6 K` | per slot, nearest perceived first: `present`, `dx / R`, `dy / R`, `cos theta_j`, `sin theta_j`, `v_j / v_max`; relative offsets in the world frame, clipped to `[-3, 3]`; empty slots are 0 |
//! | `targets` | `4 m` | per target: `known` (the agent has detected it), `dx / W`, `dy / H` (to where the agent last detected it: a moving target may have moved on), strength `T_k` as the agent knows it; unknown targets are 0 |
//! | `time_left` | 1 | `1 - step / max_steps` |
//! | `rays` | `obs_rays` | only with `obs_rays > 0`: per ray `k`, at `theta + 2 pi k / obs_rays` (anticlockwise, `k = 0` straight ahead), `min(d, obs_ray_range) / obs_ray_range` with `d` the distance from the agent's position to the first wall or obstacle along it (exact); 0 when the position is not free |
//! | `prior` | `nx * ny` | only with `obs_prior`: the probability of a target per cell (the prior map, summing to 1; flat `1 / (nx ny)` without hotspot clusters), row-major as `own_map` |
//!
//! The state is `6 n` agent poses (as `own_pose`), the global map (`nx * ny`),
//! `4 m` targets (`x / W`, `y / H`, `ever detected`, global strength),
//! `time_left` and, with `obs_prior`, the same `prior` part (no `rays`).

use crate::config::Config;

use crate::geometry::Vec2;
use crate::sim::Simulator;
use crate::uncertainty::EtaTable;

pub const POSE_LEN: usize = 6;
pub const NEIGHBOR_LEN: usize = 6;
pub const TARGET_LEN: usize = 4;
/// Clip of the relative neighbour offsets (in units of `R`) and speeds (of `v_max`).
pub const NEIGHBOR_CLIP: f32 = 3.0;

/// How an observation part's length, and so its shape, is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartShape {
    /// Always this many values: shape `(len,)`.
    Fixed(usize),
    /// One value per grid cell, row-major from the bottom-left cell: shape
    /// `(ny, nx)`.
    Map,
    /// One row of this width per neighbour slot or target: shape
    /// `(len / width, width)`.
    Rows(usize),
    /// As many values as a config field says: shape `(len,)`.
    Vector,
}

impl PartShape {
    /// The kind's name (`"fixed"`, `"map"`, `"rows"`, `"vector"`) and its
    /// width (the length of a fixed part, the row width; 0 for the others),
    /// as the binding exports them.
    pub fn describe(self) -> (&'static str, usize) {
        match self {
            PartShape::Fixed(len) => ("fixed", len),
            PartShape::Map => ("map", 0),
            PartShape::Rows(width) => ("rows", width),
            PartShape::Vector => ("vector", 0),
        }
    }
}

/// Every part an observation may have, in the order [`obs_layout_of`] writes
/// them (`rays` only with `obs_rays > 0`, `prior` only with `obs_prior`),
/// with the rule of its shape.
pub const OBS_PARTS: [(&str, PartShape); 7] = [
    ("own_pose", PartShape::Fixed(POSE_LEN)),
    ("own_map", PartShape::Map),
    ("neighbors", PartShape::Rows(NEIGHBOR_LEN)),
    ("targets", PartShape::Rows(TARGET_LEN)),
    ("time_left", PartShape::Fixed(TIME_LEFT_LEN)),
    ("rays", PartShape::Vector),
    ("prior", PartShape::Map),
];

/// The length of the `time_left` part.
const TIME_LEFT_LEN: usize = 1;

/// A named slice of a flat vector.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    pub name: &'static str,
    pub start: usize,
    pub len: usize,
}

fn layout_of(parts: &[(&'static str, usize)]) -> Vec<Part> {
    let mut start = 0;
    parts
        .iter()
        .map(|&(name, len)| {
            let part = Part { name, start, len };
            start += len;
            part
        })
        .collect()
}

/// Length of the `prior` part under `c` (0 without `obs_prior`).
fn prior_len(c: &Config) -> usize {
    if c.obs_prior {
        c.n_cells()
    } else {
        0
    }
}

/// Layout of one agent's observation under `c`.
pub fn obs_layout_of(c: &Config) -> Vec<Part> {
    let mut parts = vec![
        ("own_pose", POSE_LEN),
        ("own_map", c.n_cells()),
        ("neighbors", NEIGHBOR_LEN * c.obs_neighbors),
        ("targets", TARGET_LEN * c.n_targets),
        ("time_left", TIME_LEFT_LEN),
    ];
    if c.obs_rays > 0 {
        parts.push(("rays", c.obs_rays));
    }
    if c.obs_prior {
        parts.push(("prior", prior_len(c)));
    }
    layout_of(&parts)
}

/// Layout of the global state under `c`.
pub fn state_layout_of(c: &Config) -> Vec<Part> {
    let mut parts = vec![
        ("agents", POSE_LEN * c.n_agents),
        ("global_map", c.n_cells()),
        ("targets", TARGET_LEN * c.n_targets),
        ("time_left", 1),
    ];
    if c.obs_prior {
        parts.push(("prior", prior_len(c)));
    }
    layout_of(&parts)
}

/// Layout of one agent's observation.
pub fn obs_layout(sim: &Simulator) -> Vec<Part> {
    obs_layout_of(sim.config())
}

/// Layout of the global state.
pub fn state_layout(sim: &Simulator) -> Vec<Part> {
    state_layout_of(sim.config())
}

fn total(layout: &[Part]) -> usize {
    layout.last().map_or(0, |p| p.start + p.len)
}

pub fn obs_dim(sim: &Simulator) -> usize {
    obs_dim_of(sim.config())
}

/// The length of one agent's observation under `c`.
pub fn obs_dim_of(c: &Config) -> usize {
    total(&obs_layout_of(c))
}

pub fn state_dim(sim: &Simulator) -> usize {
    total(&state_layout(sim))
}

/// The lowest `v / v_max` of the `own_pose` part: 0, or -1 when the car can
/// reverse (`v_min < 0`, never below `-v_max`).
fn speed_low(c: &crate::config::Config) -> f32 {
    if c.v_min < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// `(low, high)` of every observation entry.
pub fn obs_bounds(sim: &Simulator) -> (Vec<f32>, Vec<f32>) {
    let c = sim.config();
    let mut low = Vec::with_capacity(obs_dim(sim));
    low.extend([0.0, 0.0, -1.0, -1.0, speed_low(c), -1.0]);
    low.extend(std::iter::repeat_n(0.0, c.n_cells()));
    for _ in 0..c.obs_neighbors {
        low.extend([
            0.0,
            -NEIGHBOR_CLIP,
            -NEIGHBOR_CLIP,
            -1.0,
            -1.0,
            -NEIGHBOR_CLIP,
        ]);
    }
    for _ in 0..c.n_targets {
        low.extend([0.0, -1.0, -1.0, 0.0]);
    }
    low.push(0.0);
    low.extend(std::iter::repeat_n(0.0, c.obs_rays + prior_len(c)));
    let high = low
        .iter()
        .map(|&l| if l < 0.0 { -l } else { 1.0 })
        .collect();
    (low, high)
}

/// `(low, high)` of every state entry.
pub fn state_bounds(sim: &Simulator) -> (Vec<f32>, Vec<f32>) {
    let c = sim.config();
    let mut low = Vec::with_capacity(state_dim(sim));
    for _ in 0..c.n_agents {
        low.extend([0.0, 0.0, -1.0, -1.0, speed_low(c), -1.0]);
    }
    low.extend(std::iter::repeat_n(
        0.0,
        c.n_cells() + TARGET_LEN * c.n_targets + 1 + prior_len(c),
    ));
    let high = low
        .iter()
        .map(|&l| if l < 0.0 { -l } else { 1.0 })
        .collect();
    (low, high)
}

/// A heading's bits, cosine and sine as the parts write them.
fn heading_of(theta: f64) -> (u64, f32, f32) {
    (theta.to_bits(), theta.cos() as f32, theta.sin() as f32)
}

/// [`heading_of`] every agent's true heading, from the sine and cosine the
/// simulator kept ([`Simulator::heading_sin_cos`]: `sin_cos` is `sin` and `cos`).
fn true_headings(sim: &Simulator) -> Vec<(u64, f32, f32)> {
    let poses = sim.poses();
    (0..poses.len())
        .map(|i| {
            let (sin, cos) = sim.heading_sin_cos(i);
            (poses[i].theta.to_bits(), cos as f32, sin as f32)
        })
        .collect()
}

/// The cosine and sine of heading `theta`, from `known` (the agents' true
/// headings, [`heading_of`] each) when it is agent `agent`'s there.
#[inline]
fn cos_sin(theta: f64, agent: usize, known: &[(u64, f32, f32)]) -> (f32, f32) {
    match known.get(agent) {
        Some(&(bits, cos, sin)) if bits == theta.to_bits() => (cos, sin),
        _ => {
            let (_, cos, sin) = heading_of(theta);
            (cos, sin)
        }
    }
}

fn push_pose(sim: &Simulator, agent: usize, known: &[(u64, f32, f32)], out: &mut impl Extend<f32>) {
    let c = sim.config();
    let pose = sim.poses()[agent];
    let (cos, sin) = cos_sin(pose.theta, agent, known);
    let control = sim.controls()[agent];
    let phi = if c.phi_max > 0.0 {
        control.phi / c.phi_max
    } else {
        0.0
    };
    out.extend([
        (pose.x / c.width).clamp(0.0, 1.0) as f32,
        (pose.y / c.height).clamp(0.0, 1.0) as f32,
        cos,
        sin,
        (control.v / c.v_max) as f32,
        phi as f32,
    ]);
}

fn time_left(sim: &Simulator) -> f32 {
    let c = sim.config();
    (1.0 - sim.step_count() as f64 / c.max_steps as f64).max(0.0) as f32
}

/// Appends `eta` of every cell at `t`, from the cells' last-scan times, as
/// `f32` ([`EtaTable::etas_f32_into`], a chunk of cells at a time).
fn push_map_etas(table: &EtaTable, t: f64, last_scan: &[f64], out: &mut impl Extend<f32>) {
    let mut buf = [0f32; MAP_CHUNK];
    for lasts in last_scan.chunks(MAP_CHUNK) {
        let etas = &mut buf[..lasts.len()];
        table.etas_f32_into(t, lasts, etas);
        out.extend(etas.iter().copied());
    }
}

/// Cells of a map converted at a time (the default grid's 200 in one go).
const MAP_CHUNK: usize = 256;

/// Appends agent `agent`'s observation to `out` (a `Vec`, or a [`SliceWriter`]
/// over an output buffer).
pub fn write_observation(sim: &Simulator, agent: usize, out: &mut impl Extend<f32>) {
    write_observation_with(sim, agent, &[], out);
}

/// [`write_observation`] with the agents' headings from `known` ([`cos_sin`]).
fn write_observation_with(
    sim: &Simulator,
    agent: usize,
    known: &[(u64, f32, f32)],
    out: &mut impl Extend<f32>,
) {
    let c = sim.config();
    push_pose(sim, agent, known, out);
    let map = sim.agent_map(agent);
    push_map_etas(sim.eta_table(), sim.time(), &map.last_scan, out);
    let me = sim.poses()[agent];
    let radius = c.perception_radius().max(f64::MIN_POSITIVE);
    let clip = |v: f64| (v as f32).clamp(-NEIGHBOR_CLIP, NEIGHBOR_CLIP);
    let seen = sim.perceived(agent);
    for slot in 0..c.obs_neighbors {
        match seen.get(slot) {
            Some(p) => {
                let (cos, sin) = cos_sin(p.pose.theta, p.agent, known);
                out.extend([
                    1.0,
                    clip((p.pose.x - me.x) / radius),
                    clip((p.pose.y - me.y) / radius),
                    cos,
                    sin,
                    clip(p.speed / c.v_max),
                ])
            }
            None => out.extend([0.0; NEIGHBOR_LEN]),
        }
    }
    for k in 0..sim.targets().len() {
        match sim.known_target(agent, k) {
            Some(strength) => {
                // Where the agent last detected it (a moving target is elsewhere now).
                let target = sim.known_target_position(agent, k);
                out.extend([
                    1.0,
                    ((target.x - me.x) / c.width) as f32,
                    ((target.y - me.y) / c.height) as f32,
                    strength as f32,
                ])
            }
            None => out.extend([0.0; TARGET_LEN]),
        }
    }
    out.extend([time_left(sim)]);
    push_rays(sim, agent, out);
    push_prior(sim, out);
}

/// The `rays` part, with `obs_rays > 0`: the distance to the first wall or
/// obstacle of the sim's world (with the episode's generated obstacles) along
/// each ray, over the range.
fn push_rays(sim: &Simulator, agent: usize, out: &mut impl Extend<f32>) {
    let c = sim.config();
    if c.obs_rays == 0 {
        return;
    }
    let pose = sim.poses()[agent];
    let (origin, range) = (pose.position(), c.obs_ray_range);
    let world = sim.world();
    if !world.is_free(origin) {
        out.extend(std::iter::repeat_n(0.0, c.obs_rays));
        return;
    }
    let rays = c.obs_rays as f64;
    out.extend((0..c.obs_rays).map(|k| {
        let angle = pose.theta + std::f64::consts::TAU * k as f64 / rays;
        let (sin, cos) = angle.sin_cos();
        let d = world.ray_distance_from_free(origin, Vec2::new(cos, sin), range);
        ((d / range) as f32).clamp(0.0, 1.0)
    }));
}

/// The `prior` part, with `obs_prior`.
fn push_prior(sim: &Simulator, out: &mut impl Extend<f32>) {
    if sim.config().obs_prior {
        out.extend(sim.prior().iter().map(|&p| p as f32));
    }
}

/// Writes into a slice front to back, so that observations go straight into a
/// caller's buffer (the vector env's output arrays) without a copy.
pub struct SliceWriter<'a> {
    buf: &'a mut [f32],
    at: usize,
}

impl<'a> SliceWriter<'a> {
    pub fn new(buf: &'a mut [f32]) -> Self {
        SliceWriter { buf, at: 0 }
    }

    /// Entries written so far.
    pub fn written(&self) -> usize {
        self.at
    }
}

impl Extend<f32> for SliceWriter<'_> {
    fn extend<I: IntoIterator<Item = f32>>(&mut self, values: I) {
        let values = values.into_iter();
        match values.size_hint() {
            // A known length (the map part): one bounds check for the run.
            (len, Some(high)) if len == high => {
                let run = &mut self.buf[self.at..self.at + len];
                let mut written = 0;
                for (slot, v) in run.iter_mut().zip(values) {
                    *slot = v;
                    written += 1;
                }
                self.at += written;
            }
            _ => {
                for v in values {
                    self.buf[self.at] = v;
                    self.at += 1;
                }
            }
        }
    }
}

/// Writes every agent's observation, row after row, into `out` (`n * obs_dim`).
pub fn write_observations(sim: &Simulator, out: &mut [f32]) {
    let mut writer = SliceWriter::new(out);
    let known = true_headings(sim);
    for i in 0..sim.config().n_agents {
        write_observation_with(sim, i, &known, &mut writer);
    }
    debug_assert_eq!(writer.written(), writer.buf.len());
}

/// Every agent's observation, row after row.
pub fn observations(sim: &Simulator) -> Vec<f32> {
    let n = sim.config().n_agents;
    let mut out = Vec::with_capacity(n * obs_dim(sim));
    let known = true_headings(sim);
    for i in 0..n {
        write_observation_with(sim, i, &known, &mut out);
    }
    out
}

/// The global state for centralised critics.
pub fn state(sim: &Simulator) -> Vec<f32> {
    let mut out = Vec::with_capacity(state_dim(sim));
    write_state(sim, &mut out);
    out
}

/// Appends the global state to `out`.
pub fn write_state(sim: &Simulator, out: &mut impl Extend<f32>) {
    let c = sim.config();
    let t = sim.time();
    for i in 0..c.n_agents {
        push_pose(sim, i, &[], out);
    }
    let map = sim.global_map();
    push_map_etas(sim.eta_table(), t, &map.last_scan, out);
    for (k, target) in sim.targets().iter().enumerate() {
        out.extend([
            (target.x / c.width) as f32,
            (target.y / c.height) as f32,
            if sim.ever_detected(k) { 1.0 } else { 0.0 },
            sim.target_strength(k) as f32,
        ]);
    }
    out.extend([time_left(sim)]);
    push_prior(sim, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Config;

    #[test]
    fn map_etas_give_each_cell_its_own_eta() {
        use crate::uncertainty::NEVER;
        let (h, tau) = (0.125, 10.0);
        let table = EtaTable::new(h, tau);
        let t = 40.0 * h;
        // runs, singles, never, off the grid, a NaN and -0.0 beside 0.0
        let last = [
            NEVER,
            NEVER,
            0.0,
            0.0,
            -0.0,
            2.0 * h,
            2.0 * h,
            0.3,
            f64::NAN,
            f64::NAN,
            5.0 * h,
            NEVER,
        ];
        let mut got = Vec::new();
        push_map_etas(&table, t, &last, &mut got);
        let want: Vec<f32> = last.iter().map(|&l| table.eta(t, l) as f32).collect();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g.to_bits(), w.to_bits(), "{got:?} {want:?}");
        }
        push_map_etas(&table, t, &[], &mut got);
        assert_eq!(got.len(), want.len());
        // several chunks, the last one short
        let long: Vec<f64> = (0..2 * MAP_CHUNK + 13)
            .map(|k| last[k % last.len()])
            .collect();
        let mut got = Vec::new();
        push_map_etas(&table, t, &long, &mut got);
        let want: Vec<u32> = long
            .iter()
            .map(|&l| (table.eta(t, l) as f32).to_bits())
            .collect();
        assert_eq!(got.iter().map(|g| g.to_bits()).collect::<Vec<_>>(), want);
    }

    #[test]
    fn all_observations_are_each_agents_observation() {
        // The shared headings of `observations` and
        // `write_observations` change no bit of any agent's observation, with
        // and without noise on the perceived headings.
        for json in [
            r#"{"n_agents": 6}"#,
            r#"{"n_agents": 5, "sigma": 0.5, "sigma_heading": 0.1, "map_sharing": "perceived"}"#,
        ] {
            let mut sim = Simulator::new(Config::from_json(json).unwrap()).unwrap();
            sim.reset(4).unwrap();
            let mut rng = crate::rng::stream(4, crate::rng::Stream::Controls);
            let n = sim.config().n_agents;
            let mut buf = vec![0.0; n * obs_dim(&sim)];
            for _ in 0..120 {
                let controls = sim.random_controls(&mut rng);
                sim.step(&controls).unwrap();
                let mut each = Vec::new();
                for i in 0..n {
                    write_observation(&sim, i, &mut each);
                }
                write_observations(&sim, &mut buf);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&observations(&sim)), bits(&each));
                assert_eq!(bits(&buf), bits(&each));
            }
        }
    }

    #[test]
    fn slice_writer_writes_runs_of_known_and_unknown_length() {
        let mut buf = [0.0f32; 6];
        let mut w = SliceWriter::new(&mut buf);
        w.extend([1.0, 2.0]);
        w.extend((3..6).map(|v| v as f32).filter(|_| true));
        w.extend([6.0]);
        assert_eq!(w.written(), 6);
        assert_eq!(buf, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    /// A sim with one agent at `pose`, facing a circle of radius 10 at (50, 50).
    fn ray_sim(rays: usize, pose: [f64; 3]) -> Simulator {
        let config = Config {
            n_agents: 1,
            obs_rays: rays,
            obs_ray_range: 40.0,
            obstacles: vec![crate::geometry::Obstacle::circle([50.0, 50.0], 10.0)],
            spawn: crate::config::SpawnMode::Explicit,
            start_poses: vec![pose],
            ..Config::default()
        };
        let mut sim = Simulator::new(config).unwrap();
        sim.reset(0).unwrap();
        sim
    }

    fn rays_of(sim: &Simulator) -> Vec<f32> {
        let layout = obs_layout(sim);
        let part = layout.iter().find(|p| p.name == "rays").unwrap();
        observations(sim)[part.start..part.start + part.len].to_vec()
    }

    #[test]
    fn rays_follow_time_left_and_turn_anticlockwise_from_the_heading() {
        // At (10, 50) facing up: ray 0 up (the top wall 50 m off, beyond the
        // 40 m range), ray 1 left (the wall, 10 m), ray 2 down (50 m), ray 3
        // right (the circle's edge at x = 40, 30 m).
        let sim = ray_sim(4, [10.0, 50.0, std::f64::consts::FRAC_PI_2]);
        let names: Vec<_> = obs_layout(&sim).iter().map(|p| p.name).collect();
        assert_eq!(
            names,
            [
                "own_pose",
                "own_map",
                "neighbors",
                "targets",
                "time_left",
                "rays"
            ]
        );
        let want = [1.0, 0.25, 1.0, 0.75];
        for (got, want) in rays_of(&sim).iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{:?}", rays_of(&sim));
        }
        assert_eq!(rays_of(&sim).len(), 4);
        let (low, high) = obs_bounds(&sim);
        let n = low.len();
        assert_eq!(n, obs_dim(&sim));
        assert_eq!(
            (&low[n - 4..], &high[n - 4..]),
            (&[0.0; 4][..], &[1.0; 4][..])
        );
        // not in the state; with a prior, rays come before it
        assert_eq!(state_dim(&sim), state_dim(&ray_sim(0, [10.0, 50.0, 0.0])));
        let mut c = sim.config().clone();
        c.obs_prior = true;
        let names: Vec<_> = obs_layout_of(&c).iter().map(|p| p.name).collect();
        assert_eq!(&names[4..], ["time_left", "rays", "prior"]);
    }

    #[test]
    fn eight_rays_at_45_degree_steps_see_the_circle_and_the_walls() {
        // At (30, 50) facing right (theta = 0): ray 0 meets the circle 10 m
        // ahead; ray 4 (behind) the left wall at 30 m; the diagonals 40 m +.
        let sim = ray_sim(8, [30.0, 50.0, 0.0]);
        let got = rays_of(&sim);
        assert!((got[0] - 0.25).abs() < 1e-6, "{got:?}");
        assert!((got[4] - 0.75).abs() < 1e-6, "{got:?}");
        for k in [1, 2, 3, 5, 6, 7] {
            assert_eq!(got[k], 1.0, "ray {k}: {got:?}");
        }
        // Turned by 90 degrees the same values move up two slots.
        let turned = rays_of(&ray_sim(8, [30.0, 50.0, -std::f64::consts::FRAC_PI_2]));
        assert!((turned[2] - 0.25).abs() < 1e-6 && (turned[6] - 0.75).abs() < 1e-6);
    }

    #[test]
    fn every_part_has_the_length_its_shape_rule_gives() {
        // The parts of every layout are OBS_PARTS' in its order, each as long
        // as its rule says (the map parts one value a cell, the rows parts one
        // row a neighbour slot or target); the optional ones only when asked.
        let mut configs = vec![Config::default()];
        for (k, grid) in [[4, 7], [1, 1], [40, 20]].into_iter().enumerate() {
            configs.push(Config {
                grid,
                obs_neighbors: k * 3,
                n_targets: 1 + 4 * k,
                obs_rays: 5 * k,
                obs_prior: k != 1,
                ..Config::default()
            });
        }
        for c in &configs {
            let layout = obs_layout_of(c);
            let mut rules = OBS_PARTS.iter();
            for part in &layout {
                let (_, rule) = rules
                    .find(|(name, _)| *name == part.name)
                    .unwrap_or_else(|| panic!("{} out of OBS_PARTS' order", part.name));
                let want = match (rule, part.name) {
                    (PartShape::Fixed(len), _) => *len,
                    (PartShape::Map, _) => c.grid[0] * c.grid[1],
                    (PartShape::Rows(width), "neighbors") => width * c.obs_neighbors,
                    (PartShape::Rows(width), _) => width * c.n_targets,
                    (PartShape::Vector, _) => c.obs_rays,
                };
                assert_eq!(part.len, want, "{}", part.name);
            }
            let has = |name| layout.iter().any(|p| p.name == name);
            assert_eq!(has("rays"), c.obs_rays > 0);
            assert_eq!(has("prior"), c.obs_prior);
            assert_eq!(
                layout.len(),
                5 + has("rays") as usize + has("prior") as usize
            );
        }
    }

    #[test]
    fn default_observations_have_no_rays() {
        let c = Config::default();
        assert_eq!(c.obs_rays, 0);
        assert!(obs_layout_of(&c).iter().all(|p| p.name != "rays"));
    }

    #[test]
    fn written_observations_match_the_collected_ones() {
        let mut sim = Simulator::new(Config::default()).unwrap();
        sim.reset(3).unwrap();
        let mut rng = crate::rng::stream(1, crate::rng::Stream::Controls);
        for _ in 0..5 {
            let controls = sim.random_controls(&mut rng);
            sim.step(&controls).unwrap();
        }
        let collected = observations(&sim);
        let mut buf = vec![f32::NAN; collected.len()];
        write_observations(&sim, &mut buf);
        assert_eq!(buf, collected);
    }
}
