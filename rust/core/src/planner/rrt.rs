//! Kinodynamic RRT over the car (the paper's Build-RRT and Extend-RRT).
//!
//! Every edge holds one sampled control for a whole number of environment
//! steps and stores the state after each step, computed exactly as the
//! environment computes it (`Arc::new(state, control, L).at(dt)` per step), so a
//! branch's controls, executed step by step, reproduce its states bit for bit.
//! An edge is kept only when the environment, driving it, would never stop it
//! (and it keeps clear of walls and obstacles, see [`Rrt::edge_is_free`]).

use rand::Rng;

use crate::config::Config;
use crate::dynamics::{push_steps, wrap_angle, yaw_rate, Arc, Control, Pose};
use crate::geometry::Vec2;
use crate::world::World;

use super::sampling::{uniform_in, Sampler};

/// Extension attempts per wanted node before growth gives up (an attempt
/// fails when every sampled control runs into something).
const ATTEMPTS_PER_NODE: usize = 3;

/// Slack on clearance-based proofs that steps are free, m (far above the
/// rounding of the arc's closed form).
const CLEARANCE_MARGIN: f64 = 1e-6;

/// Closest approach to a wall or obstacle, m, that an edge may make (except
/// in steps that start closer, checked exactly instead): edges that hug
/// obstacles would make every later step a slow exact check.
const NEAR: f64 = 0.1;

/// Smallest advance, m, of the clearance march within a step: an arc that
/// keeps coming closer than `NEAR + MIN_PROGRESS` is refused rather than
/// crept along.
const MIN_PROGRESS: f64 = 0.02;

/// Cap on the heading weight of the nearest-node metric, m/rad.
const MAX_HEADING_WEIGHT: f64 = 10.0;

/// The car and its step, as the environment drives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Car {
    /// Speed range, m/s.
    pub v_min: f64,
    pub v_max: f64,
    /// Steering limit, rad.
    pub phi_max: f64,
    /// Wheelbase `L`, m.
    pub wheelbase: f64,
    /// The environment step, s: controls are held for whole steps.
    pub dt: f64,
}

impl Car {
    /// The car and step of `config`.
    pub fn from_config(config: &Config) -> Car {
        Car {
            v_min: config.v_min,
            v_max: config.v_max,
            phi_max: config.phi_max,
            wheelbase: config.wheelbase,
            dt: config.dt,
        }
    }

    /// The heading weight of the nearest-node metric: the minimum turning
    /// radius `L / tan(phi_max)` (the arc length the car drives to turn by
    /// 1 rad at full lock), capped at 10 m so that the random headings of the
    /// samples never outweigh their positions (infinite without steering).
    pub fn heading_weight(&self) -> f64 {
        let radius = self.wheelbase / self.phi_max.tan().abs();
        if radius.is_nan() {
            MAX_HEADING_WEIGHT
        } else {
            radius.min(MAX_HEADING_WEIGHT)
        }
    }
}

/// `x >= low`, false for NaN: an unknown clearance never proves anything free.
fn at_least(x: f64, low: f64) -> bool {
    x >= low
}

/// The pose after `steps` steps of `control` from `start` in one closed form
/// (the formula of `Arc::at`, sharing the start's sine and cosine between the
/// sampled edges of one extension).
fn arc_end(
    start: Pose,
    sin0: f64,
    cos0: f64,
    control: Control,
    omega: f64,
    car: Car,
    steps: usize,
) -> Pose {
    let t = car.dt * steps as f64;
    if omega.abs() < 1e-12 {
        let d = control.v * t;
        return Pose::new(start.x + d * cos0, start.y + d * sin0, start.theta);
    }
    let theta = start.theta + omega * t;
    let (sin1, cos1) = theta.sin_cos();
    let radius = control.v / omega;
    Pose::new(
        start.x + radius * (sin1 - sin0),
        start.y - radius * (cos1 - cos0),
        theta,
    )
}

/// Build-RRT's `Flag`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Growth {
    /// `Flag = 0` (Populate Self Strategy): extend the node nearest each sample.
    Tree,
    /// `Flag = 1` (Guess Neighbour Strategy): always extend the newest node, a single branch.
    Branch,
}

/// How edges are sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RrtSettings {
    /// Controls tried per extension; the free one ending nearest the sample is kept.
    pub control_samples: usize,
    /// `[min, max]` whole env steps an edge holds its control.
    pub duration_steps: [usize; 2],
    /// Weight `w` (m/rad) of the heading in the metric
    /// `d^2 = dx^2 + dy^2 + (w * wrap(dtheta))^2`.
    pub heading_weight: f64,
}

/// One tree node: the state at the end of the edge from `parent`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Node {
    pub pose: Pose,
    /// The parent's index (the root is its own parent).
    pub parent: usize,
    /// The control held along the edge from the parent.
    pub control: Control,
    /// Env steps of the edge (0 for the root).
    pub steps: usize,
    /// Env steps from the root.
    pub depth: usize,
    /// Where the edge's states start in `Tree::states`.
    first_state: usize,
}

/// A tree rooted at node 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Tree {
    nodes: Vec<Node>,
    /// Every edge's states after each of its steps, edge after edge.
    states: Vec<Pose>,
    /// The sine and cosine of every node's heading, for the edges from it.
    sin_cos: Vec<(f64, f64)>,
}

/// Room reserved in a new tree, so that a planner's tree (the defaults grow
/// 20 nodes of 2-4 steps) rarely reallocates while it grows.
const RESERVED_NODES: usize = 32;
const RESERVED_STATES: usize = 128;

impl Tree {
    /// A tree of the root alone.
    pub fn new(root: Pose) -> Tree {
        let mut tree = Tree {
            nodes: Vec::with_capacity(RESERVED_NODES),
            states: Vec::with_capacity(RESERVED_STATES),
            sin_cos: Vec::with_capacity(RESERVED_NODES),
        };
        tree.reset(root);
        tree
    }

    /// Makes `self` the tree of `root` alone, as [`Tree::new`] would, keeping
    /// its allocations (a planner reuses one tree from decision to decision).
    pub fn reset(&mut self, root: Pose) {
        self.nodes.clear();
        self.states.clear();
        self.sin_cos.clear();
        self.nodes.push(Node {
            pose: root,
            parent: 0,
            control: Control::default(),
            steps: 0,
            depth: 0,
            first_state: 0,
        });
        self.sin_cos.push(root.theta.sin_cos());
    }

    /// Every node, root first, each after its parent.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// Nodes including the root (never 0).
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Always false: a tree has its root.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The root's pose.
    pub fn root(&self) -> Pose {
        self.nodes[0].pose
    }

    /// The states after each step of the edge into `node` (the last is the
    /// node's pose); empty for the root.
    pub fn edge_states(&self, node: usize) -> &[Pose] {
        let n = &self.nodes[node];
        &self.states[n.first_state..n.first_state + n.steps]
    }

    /// Node indices from the root to `node`, both included.
    pub fn path_to(&self, node: usize) -> Vec<usize> {
        let mut path = Vec::with_capacity(16);
        path.push(node);
        let mut k = node;
        while k != 0 {
            k = self.nodes[k].parent;
            path.push(k);
        }
        path.reverse();
        path
    }

    /// The root-to-`node` branch: the state at every step (root first) and the
    /// control of every step (one fewer).
    pub fn branch(&self, node: usize) -> (Vec<Pose>, Vec<Control>) {
        (self.branch_states(node), self.branch_controls(node))
    }

    /// The states of [`Tree::branch`] alone.
    pub fn branch_states(&self, node: usize) -> Vec<Pose> {
        // Filled from the node back: every edge's steps end at its node's depth.
        let mut states = vec![self.root(); self.nodes[node].depth + 1];
        let mut k = node;
        while k != 0 {
            let n = &self.nodes[k];
            states[n.depth - n.steps + 1..=n.depth].copy_from_slice(self.edge_states(k));
            k = n.parent;
        }
        states
    }

    /// The controls of [`Tree::branch`] alone.
    pub fn branch_controls(&self, node: usize) -> Vec<Control> {
        let mut controls = vec![Control::default(); self.nodes[node].depth];
        let mut k = node;
        while k != 0 {
            let n = &self.nodes[k];
            controls[n.depth - n.steps..n.depth].fill(n.control);
            k = n.parent;
        }
        controls
    }

    /// Number of children of every node.
    pub fn child_counts(&self) -> Vec<usize> {
        let mut counts = vec![0; self.nodes.len()];
        for n in &self.nodes[1..] {
            counts[n.parent] += 1;
        }
        counts
    }

    /// Non-root nodes without children, in index order.
    pub fn leaves(&self) -> Vec<usize> {
        let counts = self.child_counts();
        (1..self.nodes.len()).filter(|&k| counts[k] == 0).collect()
    }

    /// Adds the edge of `states` from `parent`; `sin_cos` is that of the
    /// last state's heading.
    fn push(
        &mut self,
        parent: usize,
        control: Control,
        states: &[Pose],
        sin_cos: (f64, f64),
    ) -> usize {
        self.sin_cos.push(sin_cos);
        let first_state = self.states.len();
        self.states.extend_from_slice(states);
        self.nodes.push(Node {
            pose: states[states.len() - 1],
            parent,
            control,
            steps: states.len(),
            depth: self.nodes[parent].depth + states.len(),
            first_state,
        });
        self.nodes.len() - 1
    }
}

/// Grows trees for one car in one world, with reused buffers.
#[derive(Debug, Clone)]
pub struct Rrt<'a> {
    world: &'a World,
    car: Car,
    settings: RrtSettings,
    /// The sampled edges of one extension: `(control, steps, yaw rate)`.
    edges: Vec<(Control, usize, f64)>,
    /// The states of the edge being checked, and the sine and cosine of
    /// the last one's heading.
    edge_states: Vec<Pose>,
    edge_end_sin_cos: (f64, f64),
    /// `(distance of the edge's end to the sample, edge)`.
    order: Vec<(f64, usize)>,
    /// Bounding circles of the obstacles, for quick clearance bounds.
    bounds: Vec<(Vec2, f64)>,
    /// The extreme edges' controls at `v_max` (full left, straight, full
    /// right), then, when the car can reverse (`v_min < 0`), the same at
    /// `v_min`, and their yaw rates; the first `n_extremes` are in use.
    extremes: [(Control, f64); 6],
    n_extremes: usize,
}

impl<'a> Rrt<'a> {
    /// Degenerate settings are repaired rather than rejected: at least one
    /// control sample, `1 <= min <= max` steps.
    pub fn new(world: &'a World, car: Car, settings: RrtSettings) -> Rrt<'a> {
        let low = settings.duration_steps[0].max(1);
        let high = settings.duration_steps[1].max(low);
        let extreme = |v: f64, phi: f64| {
            let control = Control { v, phi };
            (control, yaw_rate(control, car.wheelbase))
        };
        let (ahead, back) = (car.v_max, car.v_min);
        Rrt {
            world,
            car,
            settings: RrtSettings {
                control_samples: settings.control_samples.max(1),
                duration_steps: [low, high],
                heading_weight: settings.heading_weight,
            },
            edges: Vec::new(),
            edge_states: Vec::new(),
            edge_end_sin_cos: (0.0, 1.0),
            order: Vec::new(),
            bounds: world
                .obstacles
                .iter()
                .map(|o| o.bounding_circle())
                .collect(),
            extremes: [
                extreme(ahead, car.phi_max),
                extreme(ahead, 0.0),
                extreme(ahead, -car.phi_max),
                extreme(back, car.phi_max),
                extreme(back, 0.0),
                extreme(back, -car.phi_max),
            ],
            n_extremes: if car.v_min < 0.0 { 6 } else { 3 },
        }
    }

    /// Checks the edge of `steps` steps of `control` (yaw rate `omega`) from
    /// `start`, whose heading's sine and cosine are `sin_cos`, with
    /// [`Rrt::edge_is_free`], driving its states (exactly as the environment
    /// reaches them) only as far as the check reads them: a refused edge
    /// rarely needs them all, and one proved free from its start needs none.
    /// When it is free and `keep` is set, `edge_states` ends up holding all
    /// its states and `edge_end_sin_cos` the sine and cosine of the last one's
    /// heading.
    fn check_edge(
        &mut self,
        start: Pose,
        sin_cos: (f64, f64),
        control: Control,
        omega: f64,
        steps: usize,
        keep: bool,
    ) -> bool {
        let mut states = std::mem::take(&mut self.edge_states);
        states.clear();
        let mut edge = Driven {
            start,
            speed: control.v,
            omega,
            dt: self.car.dt,
            steps,
            states: &mut states,
            sin_cos,
        };
        let free = self.edge_is_free_in(start, control, &mut edge);
        if free && keep {
            self.edge_end_sin_cos = edge.finish();
        }
        self.edge_states = states;
        free
    }

    /// The metric of nearest-node search: `dx^2 + dy^2 + (w * wrap(dtheta))^2` (squared).
    pub fn distance_sq(&self, a: Pose, b: Pose) -> f64 {
        let (dx, dy) = (a.x - b.x, a.y - b.y);
        let dh = self.settings.heading_weight * wrap_angle(a.theta - b.theta);
        dx * dx + dy * dy + dh * dh
    }

    /// The node nearest `target` under [`Rrt::distance_sq`] (lowest index on ties).
    pub fn nearest(&self, tree: &Tree, target: Pose) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (k, n) in tree.nodes.iter().enumerate() {
            // `distance_sq` adds the heading's square (never negative) to
            // the position's, and rounding never makes that sum smaller: a
            // node whose position alone is no nearer cannot win, so its
            // heading (a wrap, often a `floor`) is never needed.
            let (dx, dy) = (n.pose.x - target.x, n.pose.y - target.y);
            if dx * dx + dy * dy >= best.0 {
                continue;
            }
            let d = self.distance_sq(n.pose, target);
            if d < best.0 {
                best = (d, k);
            }
        }
        best.1
    }

    /// Build-RRT: up to `nodes` nodes besides the root, from `root`, towards
    /// configurations drawn from `sampler`. Stops early when
    /// `ATTEMPTS_PER_NODE * nodes` extensions have been tried (boxed in).
    pub fn build<R: Rng + ?Sized>(
        &mut self,
        sampler: &Sampler,
        root: Pose,
        nodes: usize,
        growth: Growth,
        rng: &mut R,
    ) -> Tree {
        let mut tree = Tree::new(root);
        self.grow(&mut tree, sampler, nodes, growth, rng);
        tree
    }

    /// Build-RRT on an existing tree: extends it until it has `nodes` nodes
    /// besides the root or `ATTEMPTS_PER_NODE * nodes` extensions were tried.
    pub fn grow<R: Rng + ?Sized>(
        &mut self,
        tree: &mut Tree,
        sampler: &Sampler,
        nodes: usize,
        growth: Growth,
        rng: &mut R,
    ) {
        if !self.world.is_free(tree.root().position()) {
            return;
        }
        let attempts = nodes.saturating_mul(ATTEMPTS_PER_NODE);
        let mut tried = 0;
        while tree.len() <= nodes && tried < attempts {
            tried += 1;
            let target = sampler.sample(rng);
            let from = match growth {
                Growth::Tree => self.nearest(tree, target),
                Growth::Branch => tree.len() - 1,
            };
            self.extend(tree, from, target, rng);
        }
    }

    /// Adds, from the root, each of the three extreme edges (full left,
    /// straight, full right at `v_max` for a longest edge) that is free, and
    /// returns how many were added; when the car can reverse (`v_min < 0`),
    /// also the same three at `v_min`, backwards. Random controls rarely hit
    /// full lock, yet near an obstacle it is often the only way out; with
    /// these edges in the tree an escape the car can make is never missed by
    /// chance.
    pub fn add_extremes(&mut self, tree: &mut Tree) -> usize {
        let (root, steps) = (tree.root(), self.settings.duration_steps[1]);
        if !self.world.is_free(root.position()) {
            return 0;
        }
        let sin_cos = tree.sin_cos[0];
        let mut added = 0;
        for k in 0..self.n_extremes {
            let (control, omega) = self.extremes[k];
            if self.check_edge(root, sin_cos, control, omega, steps, true) {
                tree.push(0, control, &self.edge_states, self.edge_end_sin_cos);
                added += 1;
            }
        }
        added
    }

    /// Extend-RRT from node `from` towards `target`: simulate the car under
    /// `control_samples` sampled controls (speed in `[v_min, v_max]`, steering
    /// in `[-phi_max, phi_max]`), each held for a sampled whole number of
    /// steps, and add the edge ending nearest the target among those whose
    /// whole arc is free. Returns the new node, `None` when every edge is blocked.
    pub fn extend<R: Rng + ?Sized>(
        &mut self,
        tree: &mut Tree,
        from: usize,
        target: Pose,
        rng: &mut R,
    ) -> Option<usize> {
        let car = self.car;
        let [low, high] = self.settings.duration_steps;
        let start = tree.nodes[from].pose;
        let (start_sin, start_cos) = tree.sin_cos[from];
        let samples = self.settings.control_samples;
        self.edges.clear();
        self.order.clear();
        for k in 0..samples {
            let control = Control {
                v: uniform_in(rng, car.v_min, car.v_max),
                phi: uniform_in(rng, -car.phi_max, car.phi_max),
            };
            let steps = low + rng.random_range(0..=high - low);
            let omega = yaw_rate(control, car.wheelbase);
            self.edges.push((control, steps, omega));
            if samples > 1 {
                // Ranked by the closed-form end of the whole edge (within ~1e-12 m
                // of the step-by-step states, which only the checked edges need).
                let end = arc_end(start, start_sin, start_cos, control, omega, car, steps);
                self.order.push((self.distance_sq(end, target), k));
            } else {
                // A single sample needs no ranking.
                self.order.push((0.0, k));
            }
        }
        self.order
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for rank in 0..self.order.len() {
            let (control, steps, omega) = self.edges[self.order[rank].1];
            if self.check_edge(start, (start_sin, start_cos), control, omega, steps, true) {
                return Some(tree.push(from, control, &self.edge_states, self.edge_end_sin_cos));
            }
        }
        None
    }

    /// True when the car can keep driving from `pose`: full left, straight or
    /// full right at `v_max` (or, when it can reverse, at `v_min`) stays free
    /// (and `NEAR` clear) for a longest edge. A car facing a wall closer than
    /// it can turn away from is not live unless it can back away: without
    /// reverse it could only stop there for good.
    pub fn is_live(&mut self, pose: Pose) -> bool {
        let steps = self.settings.duration_steps[1];
        let sin_cos = pose.theta.sin_cos();
        // Straight first, then full left and full right; then backwards.
        let order: &[usize] = if self.n_extremes == 6 {
            &[1, 0, 2, 4, 3, 5]
        } else {
            &[1, 0, 2]
        };
        order.iter().any(|&k| {
            let (control, omega) = self.extremes[k];
            self.check_edge(pose, sin_cos, control, omega, steps, false)
        })
    }

    /// Clearance at `p` less the margin; from the obstacles' bounding circles
    /// (a cheap lower bound) when that already covers `need` metres, exact otherwise.
    fn room(&self, p: Vec2, need: f64) -> f64 {
        let quick = self.quick_clearance(p) - CLEARANCE_MARGIN;
        if quick >= need {
            quick
        } else {
            self.world.clearance(p) - CLEARANCE_MARGIN
        }
    }

    /// A lower bound of the clearance at `p` (to within rounding, far below
    /// `CLEARANCE_MARGIN`): the walls and the obstacles' bounding circles.
    fn quick_clearance(&self, p: Vec2) -> f64 {
        let world = self.world;
        let walls = p.x.min(world.width - p.x).min(p.y).min(world.height - p.y);
        self.bounds
            .iter()
            .map(|(c, r)| (p - c).norm() - r)
            .fold(walls, f64::min)
    }

    /// `world.clearance(p) >= NEAR + CLEARANCE_MARGIN`, taken from the
    /// bounding circles when they prove it with a margin to spare (the exact
    /// distances to polygons are the costly part of a check).
    #[inline]
    fn keeps_near(&self, p: Vec2) -> bool {
        self.quick_clearance(p) >= NEAR + 2.0 * CLEARANCE_MARGIN
            || at_least(self.world.clearance(p), NEAR + CLEARANCE_MARGIN)
    }

    /// True when every step of the edge is free, so that the environment,
    /// driving it step by step, never stops it, and, past the steps that
    /// start within `NEAR` of something, the edge keeps `NEAR` from every wall
    /// and obstacle.
    ///
    /// Steps that start within `NEAR` (only a car already against a wall)
    /// get the environment's own verdict (`World::drive_arc`), so such a car
    /// can still drive away. After that, a point with clearance `c` proves the
    /// next `c - NEAR` metres of arc free and `NEAR` clear (no point of an arc
    /// is farther from its start than its length): at a step's start that
    /// often covers whole steps at once; within a step the check marches by
    /// clearance and refuses the edge once it would come closer than
    /// `NEAR + MIN_PROGRESS`. Refusing is always safe; accepting is a proof.
    pub fn edge_is_free(&self, start: Pose, control: Control, states: &[Pose]) -> bool {
        self.edge_is_free_in(start, control, &mut &states[..])
    }

    /// [`Rrt::edge_is_free`] reading the states from `states` by index, in
    /// order, and only those that a verdict needs (never the last one unless
    /// a step must be checked from it).
    fn edge_is_free_in(&self, start: Pose, control: Control, states: &mut impl EdgeStates) -> bool {
        let world = self.world;
        let (dt, speed) = (self.car.dt, control.v.abs());
        let step_length = speed * dt;
        let len = states.steps();
        let (mut done, mut from) = (0, start);
        while done < len && !self.keeps_near(from.position()) {
            let arc = states.arc(done, from, control, self.car.wheelbase);
            if world.drive_arc(&arc, dt).blocked {
                return false;
            }
            done += 1;
            if done < len {
                from = states.state(done - 1);
            }
        }
        while done < len {
            let need = step_length * (len - done) as f64;
            let room = self.room(from.position(), need + NEAR) - NEAR;
            // A saturating cast, which truncates: the floor of every
            // non-negative ratio, 0 for negative ones and NaN, all the steps
            // for a standing car.
            let free_steps = ((room / step_length) as usize).min(len - done);
            if free_steps == 0 {
                // Less than one step of room: march along this step's arc.
                let arc = states.arc(done, from, control, self.car.wheelbase);
                let mut room = room;
                let mut t = 0.0;
                loop {
                    if !at_least(room, MIN_PROGRESS) {
                        return false;
                    }
                    t += room / speed;
                    if t >= dt {
                        break;
                    }
                    room = world.clearance(arc.at(t).position()) - CLEARANCE_MARGIN - NEAR;
                }
                done += 1;
            } else {
                done += free_steps;
            }
            if done < len {
                from = states.state(done - 1);
            }
        }
        true
    }
}

/// An edge's states as [`Rrt::edge_is_free`] reads them: state `k` is the
/// one after step `k + 1`, read in increasing `k`.
trait EdgeStates {
    /// Steps of the edge.
    fn steps(&self) -> usize;
    fn state(&mut self, k: usize) -> Pose;

    /// `Arc::new(from, control, wheelbase)`, where `from` is the state after
    /// `done` steps (the start for 0).
    fn arc(&self, _done: usize, from: Pose, control: Control, wheelbase: f64) -> Arc {
        Arc::new(from, control, wheelbase)
    }
}

impl EdgeStates for &[Pose] {
    fn steps(&self) -> usize {
        self.len()
    }

    fn state(&mut self, k: usize) -> Pose {
        self[k]
    }
}

/// An edge driven only as far as it is read, into `states`: the same
/// `push_steps` from the same state and sine and cosine, so the states are
/// those of driving the whole edge at once, bit for bit.
struct Driven<'b> {
    start: Pose,
    speed: f64,
    omega: f64,
    dt: f64,
    steps: usize,
    states: &'b mut Vec<Pose>,
    /// The sine and cosine of the last driven state's heading (the start's
    /// before the first step).
    sin_cos: (f64, f64),
}

impl Driven<'_> {
    /// Drives the rest of the edge; returns the sine and cosine of the last
    /// state's heading.
    fn finish(&mut self) -> (f64, f64) {
        if self.steps > 0 {
            self.state(self.steps - 1);
        }
        self.sin_cos
    }
}

impl EdgeStates for Driven<'_> {
    fn steps(&self) -> usize {
        self.steps
    }

    fn state(&mut self, k: usize) -> Pose {
        let have = self.states.len();
        if k >= have {
            let from = self.states.last().copied().unwrap_or(self.start);
            self.sin_cos = push_steps(
                from,
                self.sin_cos,
                self.speed,
                self.omega,
                self.dt,
                k + 1 - have,
                self.states,
            );
        }
        self.states[k]
    }

    /// From the yaw rate and the sine and cosine at hand when `from` is the
    /// last state driven (or the start): the values `Arc::new` computes.
    fn arc(&self, done: usize, from: Pose, control: Control, wheelbase: f64) -> Arc {
        if done == self.states.len() {
            Arc::with_parts(from, self.speed, self.omega, self.sin_cos)
        } else {
            Arc::new(from, control, wheelbase)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlannerSampling;
    use crate::geometry::Obstacle;
    use crate::grid::Grid;
    use crate::rng::{stream_at, Stream};

    fn setup(obstacles: Vec<Obstacle>) -> (World, Car, RrtSettings, Sampler) {
        let config = Config::default();
        let world = World::new(config.width, config.height, obstacles);
        let car = Car::from_config(&config);
        let settings = RrtSettings {
            control_samples: 4,
            duration_steps: [2, 6],
            heading_weight: car.heading_weight(),
        };
        let grid = Grid::new(150.0, 100.0, 20, 10);
        let sampler = Sampler::new(&grid, 150.0, 100.0, &[], PlannerSampling::Uniform);
        (world, car, settings, sampler)
    }

    #[test]
    fn closed_form_end_matches_stepping() {
        let car = Car::from_config(&Config::default());
        for (v, phi) in [(4.0, 0.0), (3.0, 0.5), (5.0, -0.6), (0.0, 0.3)] {
            let control = Control { v, phi };
            let start = Pose::new(20.0, 30.0, 2.8);
            let (s0, c0) = start.theta.sin_cos();
            let omega = yaw_rate(control, car.wheelbase);
            let end = arc_end(start, s0, c0, control, omega, car, 5);
            let mut state = start;
            for _ in 0..5 {
                state = Arc::new(state, control, car.wheelbase).at(car.dt);
            }
            assert!((end.x - state.x).abs() < 1e-9 && (end.y - state.y).abs() < 1e-9);
            assert!(wrap_angle(end.theta - state.theta).abs() < 1e-9);
        }
    }

    #[test]
    fn extreme_edges_are_added_when_free() {
        let (world, car, settings, _) = setup(vec![]);
        let mut rrt = Rrt::new(&world, car, settings);
        let mut tree = Tree::new(Pose::new(75.0, 50.0, 0.0));
        assert_eq!(rrt.add_extremes(&mut tree), 3);
        for (k, phi) in [(1, car.phi_max), (2, 0.0), (3, -car.phi_max)] {
            let n = tree.nodes()[k];
            assert_eq!(
                (n.parent, n.steps, n.control),
                (0, 6, Control { v: 5.0, phi })
            );
        }
        // Facing the east wall 0.5 m away: no forward edge is free.
        let mut tree = Tree::new(Pose::new(149.5, 50.0, 0.0));
        assert_eq!(rrt.add_extremes(&mut tree), 0);
    }

    #[test]
    fn a_car_facing_a_near_wall_is_not_live() {
        let (world, car, settings, _) = setup(vec![]);
        let mut rrt = Rrt::new(&world, car, settings);
        // 0.5 m from the east wall: facing it is a dead end, along it is not.
        assert!(!rrt.is_live(Pose::new(149.5, 50.0, 0.0)));
        assert!(rrt.is_live(Pose::new(149.5, 50.0, std::f64::consts::FRAC_PI_2)));
        assert!(rrt.is_live(Pose::new(75.0, 50.0, 0.0)));
    }

    #[test]
    fn heading_weight_is_the_turning_radius_capped() {
        let car = Car::from_config(&Config::default());
        assert!((car.heading_weight() - 2.5 / 0.6f64.tan()).abs() < 1e-12);
        let straight = Car {
            phi_max: 0.0,
            ..car
        };
        assert_eq!(straight.heading_weight(), MAX_HEADING_WEIGHT);
    }

    #[test]
    fn tree_grows_to_size_with_consistent_edges() {
        let (world, car, settings, sampler) = setup(vec![]);
        let mut rrt = Rrt::new(&world, car, settings);
        let mut rng = stream_at(5, Stream::Planner as u64);
        let tree = rrt.build(
            &sampler,
            Pose::new(75.0, 50.0, 0.3),
            30,
            Growth::Tree,
            &mut rng,
        );
        assert_eq!(tree.len(), 31);
        for (k, n) in tree.nodes().iter().enumerate().skip(1) {
            assert!(n.parent < k);
            assert!((2..=6).contains(&n.steps));
            assert_eq!(n.depth, tree.nodes()[n.parent].depth + n.steps);
            assert_eq!(*tree.edge_states(k).last().unwrap(), n.pose);
        }
        let leaf = tree.leaves()[0];
        let (states, controls) = tree.branch(leaf);
        assert_eq!(states.len(), controls.len() + 1);
        assert_eq!(controls.len(), tree.nodes()[leaf].depth);
        assert_eq!(*states.last().unwrap(), tree.nodes()[leaf].pose);
    }

    #[test]
    fn branches_are_their_edges_root_to_node() {
        let (world, car, settings, sampler) = setup(vec![]);
        let mut rrt = Rrt::new(&world, car, settings);
        let mut rng = stream_at(8, Stream::Planner as u64);
        let mut tree = Tree::new(Pose::new(60.0, 40.0, -2.0));
        rrt.add_extremes(&mut tree);
        rrt.grow(&mut tree, &sampler, 40, Growth::Tree, &mut rng);
        for k in 0..tree.len() {
            let (mut states, mut controls) = (vec![tree.root()], Vec::new());
            for n in tree.path_to(k).into_iter().skip(1) {
                states.extend_from_slice(tree.edge_states(n));
                controls.extend(vec![tree.nodes()[n].control; tree.nodes()[n].steps]);
            }
            assert_eq!(tree.branch(k), (states, controls), "node {k}");
        }
    }

    #[test]
    fn edges_hold_the_environments_states() {
        // Every edge, sampled or extreme, is the stepped arc of its control.
        for samples in [1, 4] {
            let (world, car, settings, sampler) = setup(vec![Obstacle::circle([70.0, 45.0], 6.0)]);
            let settings = RrtSettings {
                control_samples: samples,
                ..settings
            };
            let mut rrt = Rrt::new(&world, car, settings);
            let mut rng = stream_at(10, Stream::Planner as u64);
            let mut tree = Tree::new(Pose::new(60.0, 40.0, 3.1));
            rrt.add_extremes(&mut tree);
            rrt.grow(&mut tree, &sampler, 60, Growth::Tree, &mut rng);
            for (k, n) in tree.nodes().iter().enumerate().skip(1) {
                let mut state = tree.nodes()[n.parent].pose;
                for s in tree.edge_states(k) {
                    state = Arc::new(state, n.control, car.wheelbase).at(car.dt);
                    assert_eq!(*s, state, "node {k}");
                }
            }
        }
    }

    #[test]
    fn edges_driven_as_read_get_the_verdicts_of_whole_edges() {
        // Edges from poses near, against and inside obstacles and walls,
        // forwards and backwards: the verdict of an edge driven only as far
        // as its check reads it is that of the whole edge driven first, and
        // a free edge ends up with all its states and its end's sine and cosine.
        let obstacles = vec![
            Obstacle::circle([70.0, 45.0], 6.0),
            Obstacle::rect([20.0, 20.0], [30.0, 24.0]),
        ];
        let (world, car, settings, _) = setup(obstacles);
        let car = Car { v_min: -3.0, ..car };
        let mut rrt = Rrt::new(&world, car, settings);
        let mut rng = stream_at(12, Stream::Planner as u64);
        let (mut free, mut refused) = (0, 0);
        for k in 0..4000 {
            let (cx, cy) = [(70.0, 45.0), (25.0, 22.0), (1.0, 50.0), (75.0, 99.5)][k % 4];
            let start = Pose::new(
                cx + uniform_in(&mut rng, -9.0, 9.0),
                cy + uniform_in(&mut rng, -9.0, 9.0),
                uniform_in(&mut rng, -3.2, 3.2),
            );
            let control = Control {
                v: uniform_in(&mut rng, car.v_min, car.v_max),
                phi: uniform_in(&mut rng, -car.phi_max, car.phi_max),
            };
            let steps = 1 + k % 6;
            let omega = yaw_rate(control, car.wheelbase);
            let sin_cos = start.theta.sin_cos();
            let mut whole = Vec::new();
            let end = push_steps(start, sin_cos, control.v, omega, car.dt, steps, &mut whole);
            let want = rrt.edge_is_free(start, control, &whole);
            let got = rrt.check_edge(start, sin_cos, control, omega, steps, true);
            assert_eq!(got, want, "edge {k}");
            if want {
                assert_eq!(rrt.edge_states, whole, "edge {k}");
                assert_eq!(rrt.edge_end_sin_cos, end, "edge {k}");
                free += 1;
            } else {
                refused += 1;
            }
            assert_eq!(
                rrt.check_edge(start, sin_cos, control, omega, steps, false),
                want
            );
        }
        assert!(
            free > 500 && refused > 500,
            "{free} free, {refused} refused"
        );
    }

    #[test]
    fn nearest_is_the_first_least_distance() {
        // Against a scan of every node: positions and headings that tie,
        // headings across the wrap, NaN in a node and in the target.
        let (world, car, settings, _) = setup(vec![]);
        let rrt = Rrt::new(&world, car, settings);
        let mut rng = stream_at(13, Stream::Planner as u64);
        let mut tree = Tree::new(Pose::new(10.0, 10.0, 3.1));
        for k in 0..40 {
            let pose = match k % 5 {
                0 => Pose::new(10.0, 10.0, -3.1),
                1 => Pose::new(f64::NAN, 12.0, 0.5),
                _ => Pose::new(
                    uniform_in(&mut rng, 0.0, 30.0).round(),
                    uniform_in(&mut rng, 0.0, 30.0).round(),
                    uniform_in(&mut rng, -3.2, 3.2),
                ),
            };
            tree.push(0, Control::default(), &[pose], pose.theta.sin_cos());
        }
        for k in 0..2000 {
            let target = Pose::new(
                uniform_in(&mut rng, -5.0, 35.0).round(),
                if k == 7 {
                    f64::NAN
                } else {
                    uniform_in(&mut rng, -5.0, 35.0)
                },
                uniform_in(&mut rng, -7.0, 7.0),
            );
            let mut best = (f64::INFINITY, 0);
            for (j, n) in tree.nodes().iter().enumerate() {
                let d = rrt.distance_sq(n.pose, target);
                if d < best.0 {
                    best = (d, j);
                }
            }
            assert_eq!(rrt.nearest(&tree, target), best.1, "{target:?}");
        }
    }

    #[test]
    fn branch_growth_is_a_path() {
        let (world, car, settings, sampler) = setup(vec![]);
        let mut rrt = Rrt::new(&world, car, settings);
        let mut rng = stream_at(6, Stream::Planner as u64);
        let tree = rrt.build(
            &sampler,
            Pose::new(20.0, 20.0, 0.0),
            8,
            Growth::Branch,
            &mut rng,
        );
        assert_eq!(tree.len(), 9);
        for (k, n) in tree.nodes().iter().enumerate().skip(1) {
            assert_eq!(n.parent, k - 1);
        }
        assert_eq!(tree.leaves(), vec![8]);
    }

    #[test]
    fn a_boxed_in_root_grows_nothing() {
        // A root inside an obstacle, and one in a 1 m pocket that no edge of at
        // least 1 m (2 steps at v_min = 1 m/s) fits in.
        let (world, car, settings, sampler) = setup(vec![Obstacle::circle([50.0, 50.0], 5.0)]);
        let mut rrt = Rrt::new(&world, car, settings);
        let mut rng = stream_at(7, Stream::Planner as u64);
        let tree = rrt.build(
            &sampler,
            Pose::new(50.0, 50.0, 0.0),
            20,
            Growth::Tree,
            &mut rng,
        );
        assert_eq!(tree.len(), 1);
        let walls = vec![
            Obstacle::rect([8.0, 8.0], [12.0, 9.5]),
            Obstacle::rect([8.0, 10.5], [12.0, 12.0]),
            Obstacle::rect([8.0, 8.0], [9.5, 12.0]),
            Obstacle::rect([10.5, 8.0], [12.0, 12.0]),
        ];
        let (world, car, settings, sampler) = setup(walls);
        let car = Car { v_min: 1.0, ..car };
        let mut rrt = Rrt::new(&world, car, settings);
        let tree = rrt.build(
            &sampler,
            Pose::new(10.0, 10.0, 0.0),
            20,
            Growth::Tree,
            &mut rng,
        );
        assert_eq!(tree.len(), 1);
    }
}
