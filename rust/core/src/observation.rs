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
//! | `prior` | `nx * ny` | only with `obs_prior`: the probability of a target per cell (the prior map, summing to 1; flat `1 / (nx ny)` without hotspot clusters), row-major as `own_map` |
//!
//! The state is `6 n` agent poses (as `own_pose`), the global map (`nx * ny`),
//! `4 m` targets (`x / W`, `y / H`, `ever detected`, global strength),
//! `time_left` and, with `obs_prior`, the same `prior` part.

use crate::config::Config;

use crate::sim::Simulator;
use crate::uncertainty::EtaTable;

pub const POSE_LEN: usize = 6;
pub const NEIGHBOR_LEN: usize = 6;
pub const TARGET_LEN: usize = 4;
/// Clip of the relative neighbour offsets (in units of `R`) and speeds (of `v_max`).
pub const NEIGHBOR_CLIP: f32 = 3.0;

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
        ("time_left", 1),
    ];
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
    low.extend(std::iter::repeat_n(0.0, prior_len(c)));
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

fn push_pose(sim: &Simulator, agent: usize, out: &mut impl Extend<f32>) {
    let c = sim.config();
    let pose = sim.poses()[agent];
    let control = sim.controls()[agent];
    let phi = if c.phi_max > 0.0 {
        control.phi / c.phi_max
    } else {
        0.0
    };
    out.extend([
        (pose.x / c.width).clamp(0.0, 1.0) as f32,
        (pose.y / c.height).clamp(0.0, 1.0) as f32,
        pose.theta.cos() as f32,
        pose.theta.sin() as f32,
        (control.v / c.v_max) as f32,
        phi as f32,
    ]);
}

fn time_left(sim: &Simulator) -> f32 {
    let c = sim.config();
    (1.0 - sim.step_count() as f64 / c.max_steps as f64).max(0.0) as f32
}

/// Appends `eta` of every cell at `t`, from the cells' last-scan times, as `f32`.
/// Neighbouring cells are often scanned at the same instant (or never): a run
/// of equal times reuses the value of its first cell instead of looking it up
/// again (the same value, as `eta` depends on the time alone).
fn push_map_etas(table: &EtaTable, t: f64, last_scan: &[f64], out: &mut impl Extend<f32>) {
    let Some(&first) = last_scan.first() else {
        return;
    };
    let mut previous = (first.to_bits(), table.eta(t, first) as f32);
    out.extend(last_scan.iter().map(|&last| {
        if last.to_bits() != previous.0 {
            previous = (last.to_bits(), table.eta(t, last) as f32);
        }
        previous.1
    }));
}

/// Appends agent `agent`'s observation to `out` (a `Vec`, or a [`SliceWriter`]
/// over an output buffer).
pub fn write_observation(sim: &Simulator, agent: usize, out: &mut impl Extend<f32>) {
    let c = sim.config();
    let t = sim.time();
    push_pose(sim, agent, out);
    let map = sim.agent_map(agent);
    push_map_etas(sim.eta_table(), t, &map.last_scan, out);
    let me = sim.poses()[agent];
    let radius = c.perception_radius().max(f64::MIN_POSITIVE);
    let clip = |v: f64| (v as f32).clamp(-NEIGHBOR_CLIP, NEIGHBOR_CLIP);
    let seen = sim.perceived(agent);
    for slot in 0..c.obs_neighbors {
        match seen.get(slot) {
            Some(p) => out.extend([
                1.0,
                clip((p.pose.x - me.x) / radius),
                clip((p.pose.y - me.y) / radius),
                p.pose.theta.cos() as f32,
                p.pose.theta.sin() as f32,
                clip(p.speed / c.v_max),
            ]),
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
    push_prior(sim, out);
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
    for i in 0..sim.config().n_agents {
        write_observation(sim, i, &mut writer);
    }
    debug_assert_eq!(writer.written(), writer.buf.len());
}

/// Every agent's observation, row after row.
pub fn observations(sim: &Simulator) -> Vec<f32> {
    let n = sim.config().n_agents;
    let mut out = Vec::with_capacity(n * obs_dim(sim));
    for i in 0..n {
        write_observation(sim, i, &mut out);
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
        push_pose(sim, i, out);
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
    fn runs_of_equal_scan_times_give_each_cell_its_own_eta() {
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
