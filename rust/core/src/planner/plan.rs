//! One IDC decision (the paper's Proposed Cooperative Search Algorithm for
//! one agent): guess each perceived neighbour's trajectory, grow the agent's
//! own tree, score `d` of its branches against the guesses, keep the best.

use rand::Rng;

use crate::config::{Config, NeighborGuess, PlannerCost, PlannerSampling, PlannerVariant};
use crate::dynamics::{Control, Pose};
use crate::geometry::Vec2;
use crate::grid::Grid;
use crate::perception::Perceived;
use crate::uncertainty::ScanMap;
use crate::world::World;

use super::frechet::{discrete_frechet_below, discrete_frechet_upper_bound};
use super::gain::branch_gains;
use super::guess::{constant_velocity_guess, rrt_guess_in};
use super::hull::{convex_hull_into, polygon_area};
use super::rrt::{Car, Growth, Rrt, RrtSettings, Tree};
use super::sampling::Sampler;

/// Everything one agent knows when it plans, nothing about other agents
/// beyond what it perceives. The simulator builds it from its state
/// (`Simulator::plan_input`); the planner does not know the simulator.
#[derive(Debug, Clone, Copy)]
pub struct PlanInput<'a> {
    /// Car limits, `dt`, sensor and perception radii, `tau`, area size.
    pub config: &'a Config,
    pub world: &'a World,
    pub grid: &'a Grid,
    /// The agent's true pose (the tree's root).
    pub pose: Pose,
    /// The control the agent applied in the last step.
    pub last_control: Control,
    /// The agent's own map `U_i`.
    pub map: &'a ScanMap,
    /// The neighbours it perceives (noisy estimates), nearest first.
    pub perceived: &'a [Perceived],
    /// The current time, s.
    pub time: f64,
    /// The prior map (probability of a target per cell, summing to 1) when
    /// the scenario has one (`hotspots`); `None` otherwise.
    pub prior: Option<&'a [f64]>,
}

/// The planner's knobs, always derived from a [`Config`] (its `planner_*`,
/// `replan_every`, `neighbor_guess` and `guess_nodes` fields).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerSettings {
    /// Ours (`Tuned`) or the paper's literal algorithm (`Paper`).
    pub variant: PlannerVariant,
    /// RRT nodes `l` besides the root.
    pub nodes: usize,
    /// Candidate strategies `d`.
    pub branches: usize,
    pub control_samples: usize,
    /// `[min, max]` env steps per edge.
    pub duration_steps: [usize; 2],
    pub cost: PlannerCost,
    pub weight_frechet: f64,
    pub weight_hull: f64,
    pub weight_uncertainty: f64,
    pub weight_separation: f64,
    pub sampling: PlannerSampling,
    /// Env steps a plan is followed before replanning (used by the caller).
    pub replan_every: usize,
    pub neighbor_guess: NeighborGuess,
    /// Nodes of each single-branch neighbour guess.
    pub guess_nodes: usize,
}

impl PlannerSettings {
    /// The settings of `config`'s planner fields.
    pub fn from_config(config: &Config) -> PlannerSettings {
        PlannerSettings {
            variant: config.planner_variant,
            nodes: config.planner_nodes,
            branches: config.planner_branches,
            control_samples: config.planner_control_samples,
            duration_steps: config.planner_duration_steps,
            cost: config.planner_cost,
            weight_frechet: config.planner_weight_frechet,
            weight_hull: config.planner_weight_hull,
            weight_uncertainty: config.planner_weight_uncertainty,
            weight_separation: config.planner_weight_separation,
            sampling: config.planner_sampling,
            replan_every: config.replan_every,
            neighbor_guess: config.neighbor_guess,
            guess_nodes: config.guess_nodes,
        }
    }
}

impl From<&Config> for PlannerSettings {
    fn from(config: &Config) -> Self {
        PlannerSettings::from_config(config)
    }
}

/// The outcome of one decision.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Plan {
    /// One control per env step of the chosen branch (never empty).
    pub controls: Vec<Control>,
    /// The state at every step of the chosen branch, start included
    /// (`controls.len() + 1` states), exactly as `World::drive` reaches them.
    pub chosen: Vec<Pose>,
    /// Index of the chosen branch in `candidates`; `None` when the tree could
    /// not grow and the plan is the one-step fallback.
    pub chosen_index: Option<usize>,
    /// Every candidate branch, state at every step, start included.
    pub candidates: Vec<Vec<Pose>>,
    /// The score `J_k` of each candidate (argmax chosen).
    pub scores: Vec<f64>,
    /// The uncertainty each candidate would remove on `U_i`, as a fraction of
    /// the map per second of the branch.
    pub removal_rates: Vec<f64>,
    /// The guessed trajectory of each perceived neighbour, in perceived order.
    pub guesses: Vec<Vec<Pose>>,
    /// Candidate-versus-guess cost evaluations: with neighbours, one per
    /// (candidate, guess) pair for `"frechet"` or a separation term
    /// (`d * N_r`, not `(N_r + 1)^d`), plus one hull per candidate (over it
    /// and all guesses) for `"hull"`; 0 without neighbours.
    pub evaluations: usize,
    /// Nodes added to the agent's tree and to the RRT guesses.
    pub nodes_expanded: usize,
}

/// Plans for one agent: draws only from `rng`, so agents planned in any order
/// or in parallel (each with its own stream) get the same plans. Never panics;
/// when no edge can leave the start, the plan is one step of the safest control.
///
/// 1. Build-RRT (`Flag = 0`): a tree of `l` nodes from the true pose, its
///    configurations importance-sampled from `U_i` (or uniform). Its first
///    nodes are the free ones of the three extreme edges from the root (full
///    left, straight, full right at `v_max`, see [`Rrt::add_extremes`]).
/// 2. Candidates: the `d` live leaves (not heading into a dead end) whose
///    root-to-leaf branch removes the most uncertainty per step (ties: deeper,
///    then lower index), topped up with inner nodes when the tree has fewer
///    than `d` live leaves; dead ends only when nothing is live. Branches
///    differ in length and only their first `replan_every` steps are driven,
///    so the rate, not the total, compares them fairly (ranking by the total
///    picks the longest branches and herds the agents: see `docs/planner.md`).
/// 3. Guesses: per perceived neighbour, a single-branch RRT (`Flag = 1`) over
///    `U_i` from its perceived pose, or a constant-velocity straight line over
///    the longest candidate's horizon.
/// 4. Score, argmax over k (lowest k on ties). Without neighbours
///    `J_k = u_k`, the uncertainty term alone; with neighbours
///    `J_k = w_u u_k + w_f min_j Frechet(k, j) / R` (`"frechet"`), or
///    `+ w_h hull_area(k and all guesses) / (W H)` (`"hull"`), or `w_u u_k`
///    alone (`"uncertainty"`), plus `w_s min(min_j closest(k, j), R) / R` when
///    `planner_weight_separation > 0`, where `closest` is the smallest distance
///    between the two trajectories at the same step. `u_k` is the summed
///    `eta` (at the current time, on `U_i`) of the distinct cells whose centre
///    comes within the sensor radius of a state of the branch, divided by the
///    number of cells and by the branch's duration in seconds.
///
/// The paper variant ([`PlannerVariant::Paper`]) runs the algorithm as the
/// paper writes it: a plain RRT of `l` nodes (no extreme root edges), `d`
/// leaves selected at random as the candidates (no ranking, no dead-end
/// filter), guesses of `l` nodes too, and `J_k` the bare interaction cost:
/// `min_j Frechet(k, j)` in metres or the hull area in square metres (no
/// uncertainty or separation term, no weights). With no neighbour perceived
/// every `J_k` is 0 and the first selected leaf, a random branch, is driven.
pub fn plan<R: Rng + ?Sized>(
    input: &PlanInput<'_>,
    settings: &PlannerSettings,
    rng: &mut R,
) -> Plan {
    let (cfg, grid, world) = (input.config, input.grid, input.world);
    let rules = VariantRules::resolve(settings, cfg);
    let mut scratch = Scratch::take();
    let eta = weighted_etas(input, std::mem::take(&mut scratch.eta));
    let cumulative = std::mem::take(&mut scratch.cumulative);
    let sampler = Sampler::new_in(
        grid,
        cfg.width,
        cfg.height,
        &eta,
        settings.sampling,
        cumulative,
    );
    let car = Car::from_config(cfg);
    let mut rrt = Rrt::new(world, car, rrt_settings(settings, &car));

    // 1. Build-RRT (`Flag = 0`) from the true pose.
    let mut tree = scratch.tree_at(input.pose);
    if rules.root_extremes {
        rrt.add_extremes(&mut tree);
    }
    rrt.grow(&mut tree, &sampler, settings.nodes, Growth::Tree, rng);
    let mut nodes_expanded = tree.len() - 1;

    // 2. The candidates: `d` end nodes, each with its root-to-node branch.
    let gains = branch_gains(&tree, grid, &eta, cfg.sensor_radius);
    let picks = match rules.candidates {
        CandidateRule::RankedLive => pick_candidates(&mut rrt, &tree, &gains, settings.branches),
        CandidateRule::RandomLeaves => random_leaves(&tree, settings.branches, rng),
    };
    if picks.is_empty() {
        return fallback(input, &car, nodes_expanded);
    }
    // A branch's steps are its end node's depth; only the chosen one's
    // controls are needed, and they are made once it is chosen.
    let branches: Vec<Vec<Pose>> = picks.iter().map(|&k| tree.branch_states(k)).collect();
    let steps: Vec<usize> = picks.iter().map(|&k| tree.nodes()[k].depth).collect();

    // 3. One guessed trajectory per perceived neighbour.
    let horizon = steps.iter().copied().max().unwrap_or(0);
    let mut guess_tree = scratch.guess_tree.take();
    let guesses: Vec<Vec<Pose>> = input
        .perceived
        .iter()
        .map(|seen| match settings.neighbor_guess {
            NeighborGuess::Rrt => {
                let into = guess_tree.get_or_insert_with(|| Tree::new(seen.pose));
                let (states, grown) =
                    rrt_guess_in(&mut rrt, &sampler, seen.pose, rules.guess_nodes, rng, into);
                nodes_expanded += grown;
                states
            }
            NeighborGuess::ConstantVelocity => {
                constant_velocity_guess(world, &car, seen.pose, seen.speed, horizon)
            }
        })
        .collect();

    // 4. Score every candidate against the guesses; the argmax is driven.
    let removal_rates: Vec<f64> = picks
        .iter()
        .zip(&steps)
        .map(|(&k, &steps)| removal_rate(gains[k], steps, grid.len(), cfg.dt))
        .collect();
    let mut scorer = Scorer::new(rules.score, &guesses);
    let scores: Vec<f64> = branches
        .iter()
        .zip(&removal_rates)
        .map(|(states, &rate)| scorer.score(states, rate))
        .collect();
    let best = argmax(&scores);
    let controls = tree.branch_controls(picks[best]);

    scratch.put_back(eta, sampler, tree, guess_tree);
    Plan {
        controls,
        chosen: branches[best].clone(),
        chosen_index: Some(best),
        candidates: branches,
        scores,
        removal_rates,
        guesses,
        evaluations: scorer.evaluations,
        nodes_expanded,
    }
}

/// The tree-growing knobs of `settings` for `car`.
fn rrt_settings(settings: &PlannerSettings, car: &Car) -> RrtSettings {
    RrtSettings {
        control_samples: settings.control_samples,
        duration_steps: settings.duration_steps,
        heading_weight: car.heading_weight(),
    }
}

/// The fraction of the map's uncertainty (of `cells` cells) that a branch of
/// `steps` steps of `dt` seconds removes per second, `gain` being what it removes.
fn removal_rate(gain: f64, steps: usize, cells: usize, dt: f64) -> f64 {
    let seconds = (steps.max(1) as f64) * dt;
    gain / (cells as f64).max(1.0) / seconds
}

/// The agent's `eta` of every cell at the current time (into `eta`), each
/// weighted by the prior when the scenario has one: with a prior, a cell's
/// uncertainty counts in proportion to the probability of a target in it
/// (relative to a flat prior), so the sampler, the branch gains and the
/// guesses all see `eta_c * p_c * cells`.
fn weighted_etas(input: &PlanInput<'_>, mut eta: Vec<f64>) -> Vec<f64> {
    let cells = input.grid.len();
    agent_etas_into(input.map, cells, input.time, input.config.tau, &mut eta);
    if let Some(prior) = input.prior {
        let cells = cells as f64;
        for (e, p) in eta.iter_mut().zip(prior) {
            *e *= p * cells;
        }
    }
    eta
}

/// The rules that tell the two [`PlannerVariant`]s apart, resolved once per
/// decision so that [`plan()`] itself is one loop for both.
#[derive(Debug, Clone, Copy, PartialEq)]
struct VariantRules {
    /// Start the tree with the free extreme edges from the root
    /// ([`Rrt::add_extremes`]) before sampling.
    root_extremes: bool,
    /// How the `d` candidates are picked from the tree.
    candidates: CandidateRule,
    /// Nodes of each RRT neighbour guess.
    guess_nodes: usize,
    /// How a candidate is scored.
    score: ScoreRule,
}

/// How the candidates are picked from the agent's tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CandidateRule {
    /// The best live nodes by uncertainty removed per step ([`pick_candidates`]).
    RankedLive,
    /// Leaves drawn at random, as the paper does ([`random_leaves`]).
    RandomLeaves,
}

/// The score `J_k` of a candidate: with neighbours,
/// `uncertainty * u_k + frechet * min_j Frechet / frechet_scale` (or
/// `+ hull * area / hull_scale`, by `cost`), plus
/// `separation * min(closest, R) / R` when `separation > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ScoreRule {
    cost: PlannerCost,
    uncertainty: f64,
    frechet: f64,
    hull: f64,
    separation: f64,
    frechet_scale: f64,
    hull_scale: f64,
    /// `R`, the perception radius (or 1), of the separation term.
    separation_radius: f64,
    /// With nobody perceived, `J_k = u_k` when true, otherwise every `J_k`
    /// is 0 and the first candidate is driven.
    rate_alone: bool,
}

impl VariantRules {
    fn resolve(settings: &PlannerSettings, config: &Config) -> VariantRules {
        let radius = positive_or_one(config.perception_radius());
        let area = positive_or_one(config.width * config.height);
        match settings.variant {
            PlannerVariant::Tuned => VariantRules {
                root_extremes: true,
                candidates: CandidateRule::RankedLive,
                guess_nodes: settings.guess_nodes,
                score: ScoreRule {
                    cost: settings.cost,
                    uncertainty: settings.weight_uncertainty,
                    frechet: settings.weight_frechet,
                    hull: settings.weight_hull,
                    separation: settings.weight_separation,
                    frechet_scale: radius,
                    hull_scale: area,
                    separation_radius: radius,
                    rate_alone: true,
                },
            },
            // The paper's literal algorithm: a plain tree, random leaves,
            // guesses as large as the agent's own tree, and the bare
            // interaction cost (no weights, no other terms) as the score.
            PlannerVariant::Paper => VariantRules {
                root_extremes: false,
                candidates: CandidateRule::RandomLeaves,
                guess_nodes: settings.nodes,
                score: ScoreRule {
                    cost: settings.cost,
                    uncertainty: 0.0,
                    frechet: 1.0,
                    hull: 1.0,
                    separation: 0.0,
                    frechet_scale: 1.0,
                    hull_scale: 1.0,
                    separation_radius: radius,
                    rate_alone: false,
                },
            },
        }
    }
}

/// Scores candidates against one decision's guesses, counting the cost
/// evaluations; its buffers serve every candidate.
struct Scorer {
    rule: ScoreRule,
    /// The guesses' positions, in perceived order.
    guesses: Vec<Vec<Vec2>>,
    /// The hull of all the guesses (for the hull cost), shared by every
    /// candidate's hull.
    guess_hull: Vec<Vec2>,
    /// Whether each candidate is compared with each guess.
    pairwise: bool,
    evaluations: usize,
    row: Vec<f64>,
    /// The candidate's positions.
    points: Vec<Vec2>,
    buffer: Vec<Vec2>,
    hull: Vec<Vec2>,
}

impl Scorer {
    fn new(rule: ScoreRule, guesses: &[Vec<Pose>]) -> Scorer {
        let guesses: Vec<Vec<Vec2>> = guesses.iter().map(|g| positions(g)).collect();
        let mut guess_hull = Vec::new();
        if rule.cost == PlannerCost::Hull && !guesses.is_empty() {
            let mut all: Vec<Vec2> = guesses.iter().flatten().copied().collect();
            convex_hull_into(&mut all, &mut guess_hull);
        }
        Scorer {
            rule,
            guesses,
            guess_hull,
            pairwise: rule.cost == PlannerCost::Frechet || rule.separation > 0.0,
            evaluations: 0,
            row: Vec::new(),
            points: Vec::new(),
            buffer: Vec::new(),
            hull: Vec::new(),
        }
    }

    /// `J_k` of the candidate through `states`, which removes `rate` of the
    /// map's uncertainty per second.
    fn score(&mut self, states: &[Pose], rate: f64) -> f64 {
        let rule = self.rule;
        if self.guesses.is_empty() {
            return if rule.rate_alone { rate } else { 0.0 };
        }
        let mut points = std::mem::take(&mut self.points);
        points.clear();
        points.extend(states.iter().map(Pose::position));
        let mut score = rule.uncertainty * rate;
        if self.pairwise {
            self.evaluations += self.guesses.len();
        }
        match rule.cost {
            PlannerCost::Frechet => {
                // Exact min over the guesses: each distance is abandoned as
                // soon as it provably cannot beat the nearest so far, which
                // starts at the greedy coupling's cost with the first guess
                // (an upper bound of its distance from the programme's own
                // squared distances, so the min keeps every bit).
                let mut nearest = discrete_frechet_upper_bound(&points, &self.guesses[0]);
                for g in &self.guesses {
                    nearest =
                        nearest.min(discrete_frechet_below(&points, g, nearest, &mut self.row));
                }
                score += rule.frechet * nearest / rule.frechet_scale;
            }
            PlannerCost::Hull => {
                self.buffer.clear();
                self.buffer.extend_from_slice(&points);
                self.buffer.extend_from_slice(&self.guess_hull);
                convex_hull_into(&mut self.buffer, &mut self.hull);
                self.evaluations += 1;
                score += rule.hull * polygon_area(&self.hull) / rule.hull_scale;
            }
            PlannerCost::Uncertainty => {}
        }
        if rule.separation > 0.0 {
            let radius = rule.separation_radius;
            let closest = self
                .guesses
                .iter()
                .map(|g| closest_approach(&points, g))
                .fold(f64::INFINITY, f64::min);
            score += rule.separation * closest.min(radius) / radius;
        }
        self.points = points;
        score
    }
}

fn positions(states: &[Pose]) -> Vec<Vec2> {
    states.iter().map(Pose::position).collect()
}

/// Entries of the per-thread memo of `eta` by gap (a power of two).
const ETA_MEMO: usize = 1024;

/// `eta` by the gap `t - last` since a cell's last scan, for one `tau`:
/// `eta(t, last, tau)` depends on `t` and `last` only through that gap, and
/// the gaps of a map on the instant grid are few and recur from decision to
/// decision, so most of a decision's `exp` calls are lookups. Direct-mapped:
/// a slot holds the gap's bits and the value the formula gives for exactly
/// that gap, so a hit is bit for bit what the formula would return.
struct EtaMemo {
    tau_bits: u64,
    keys: [u64; ETA_MEMO],
    values: [f64; ETA_MEMO],
}

impl EtaMemo {
    /// The formula, as `uncertainty::eta` computes it (`gap - 0.0 == gap`
    /// for every float, so the subtraction inside changes no bit).
    #[inline]
    fn formula(gap: f64, tau: f64) -> f64 {
        crate::uncertainty::eta(gap, 0.0, tau)
    }

    /// Every slot holds the never-scanned gap (`+inf`) and its value.
    fn reset(&mut self, tau: f64) {
        self.tau_bits = tau.to_bits();
        self.keys.fill(f64::INFINITY.to_bits());
        self.values.fill(Self::formula(f64::INFINITY, tau));
    }

    #[inline]
    fn slot(bits: u64) -> usize {
        (bits.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - ETA_MEMO.trailing_zeros())) as usize
    }

    #[inline]
    fn eta(&mut self, gap: f64, tau: f64) -> f64 {
        let bits = gap.to_bits();
        let slot = Self::slot(bits);
        if self.keys[slot] != bits {
            self.keys[slot] = bits;
            self.values[slot] = Self::formula(gap, tau);
        }
        self.values[slot]
    }
}

thread_local! {
    static ETA_BY_GAP: std::cell::RefCell<Option<Box<EtaMemo>>> =
        const { std::cell::RefCell::new(None) };
}

/// A decision's buffers, kept per thread between decisions so that their
/// allocations (a few KiB, past the allocator's fast path) are made once:
/// the `eta` of every cell, the sampler's cumulative weights, the agent's
/// tree and the tree of the guesses. Nothing in them carries over: each is
/// cleared or overwritten before it is read.
#[derive(Default)]
struct Scratch {
    eta: Vec<f64>,
    cumulative: Vec<f64>,
    tree: Option<Tree>,
    guess_tree: Option<Tree>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

impl Scratch {
    /// The thread's buffers, left empty in their place until
    /// [`Scratch::put_back`] (a fallback plan does not put them back: the
    /// next decision makes them afresh).
    #[inline]
    fn take() -> Scratch {
        SCRATCH.with(|s| std::mem::take(&mut *s.borrow_mut()))
    }

    /// The kept tree (or a new one), reset to the single node `root`.
    #[inline]
    fn tree_at(&mut self, root: Pose) -> Tree {
        match self.tree.take() {
            Some(mut tree) => {
                tree.reset(root);
                tree
            }
            None => Tree::new(root),
        }
    }

    /// Keeps a finished decision's buffers for the thread's next decision.
    #[inline]
    fn put_back(mut self, eta: Vec<f64>, sampler: Sampler, tree: Tree, guess_tree: Option<Tree>) {
        self.eta = eta;
        self.cumulative = sampler.into_buffer();
        self.tree = Some(tree);
        self.guess_tree = guess_tree;
        SCRATCH.with(|s| *s.borrow_mut() = self);
    }
}

/// The agent's `eta` at `time` for each of `cells` cells of `map` (1 for a
/// cell the map lacks): exactly `uncertainty::eta(time, last, tau)` per cell,
/// read from the thread's memo where the same gap was seen before.
#[cfg(test)]
fn agent_etas(map: &ScanMap, cells: usize, time: f64, tau: f64) -> Vec<f64> {
    let mut eta = Vec::new();
    agent_etas_into(map, cells, time, tau, &mut eta);
    eta
}

/// [`agent_etas`] written into `eta` (its old contents dropped).
fn agent_etas_into(map: &ScanMap, cells: usize, time: f64, tau: f64, eta: &mut Vec<f64>) {
    ETA_BY_GAP.with(|memo| {
        let mut memo = memo.borrow_mut();
        let memo = memo.get_or_insert_with(|| {
            let mut fresh = Box::new(EtaMemo {
                tau_bits: 0,
                keys: [0; ETA_MEMO],
                values: [0.0; ETA_MEMO],
            });
            fresh.reset(tau);
            fresh
        });
        if memo.tau_bits != tau.to_bits() {
            memo.reset(tau);
        }
        let known = map.last_scan.len().min(cells);
        eta.clear();
        eta.extend(
            map.last_scan[..known]
                .iter()
                .map(|&last| memo.eta(time - last, tau)),
        );
        eta.resize(cells, 1.0);
    })
}

/// The smallest distance between the two trajectories at the same step
/// (over the steps both cover).
pub fn closest_approach(a: &[Vec2], b: &[Vec2]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm())
        .fold(f64::INFINITY, f64::min)
}

fn positive_or_one(x: f64) -> f64 {
    if x.is_finite() && x > 0.0 {
        x
    } else {
        1.0
    }
}

/// The first index of the largest score; NaN never wins.
fn argmax(scores: &[f64]) -> usize {
    let mut best = 0;
    for (k, &s) in scores.iter().enumerate() {
        if s > scores[best] || scores[best].is_nan() {
            best = k;
        }
    }
    best
}

/// The paper variant's candidates: `d` leaves of the tree drawn uniformly
/// without replacement ("a random selection over possible decision
/// strategies"), in the order drawn; every leaf when there are at most `d`.
fn random_leaves<R: Rng + ?Sized>(tree: &Tree, d: usize, rng: &mut R) -> Vec<usize> {
    let mut leaves = tree.leaves();
    let d = d.min(leaves.len());
    for k in 0..d {
        let j = rng.random_range(k..leaves.len());
        leaves.swap(k, j);
    }
    leaves.truncate(d);
    leaves
}

/// The candidate end nodes: the `d` best live nodes (leaves by gain per step,
/// then depth, then index; then inner non-root nodes the same way if there
/// are fewer than `d` live leaves). Dead ends (see [`Rrt::is_live`]) are
/// candidates only when no node is live, so a plan never heads into a spot
/// the agent cannot drive out of unless nothing else is possible; there may
/// then be fewer than `d` candidates.
fn pick_candidates(rrt: &mut Rrt<'_>, tree: &Tree, gains: &[f64], d: usize) -> Vec<usize> {
    let nodes = tree.nodes();
    let counts = tree.child_counts();
    // Each node's rank as one integer key, made once rather than at every
    // comparison of the sorts: gain per step of the branch (uncertainty
    // removed per unit time) descending in `total_cmp`'s order, then depth
    // descending, then index ascending. The keys are distinct (the index is
    // in them), so the sorted order is the one ranking.
    let key = |k: usize| {
        let rate = gains[k] / nodes[k].depth.max(1) as f64;
        (descending(rate), std::cmp::Reverse(nodes[k].depth), k)
    };
    let mut leaves = Vec::with_capacity(nodes.len());
    let mut inner = Vec::with_capacity(nodes.len());
    for (k, &children) in counts.iter().enumerate().skip(1) {
        if children == 0 {
            leaves.push(key(k));
        } else {
            inner.push(k);
        }
    }
    leaves.sort_unstable();
    // Best first: live leaves, live inner nodes, then the dead ends in the same
    // order; liveness is checked lazily, only until d live nodes are found
    // (and the inner nodes are ranked only when the leaves fall short).
    let (mut picks, mut dead) = (Vec::with_capacity(d), Vec::new());
    let mut consider = |k: usize, picks: &mut Vec<usize>| {
        if rrt.is_live(nodes[k].pose) {
            picks.push(k);
        } else {
            dead.push(k);
        }
    };
    for &(_, _, k) in &leaves {
        if picks.len() == d {
            break;
        }
        consider(k, &mut picks);
    }
    if picks.len() < d {
        let mut inner: Vec<_> = inner.into_iter().map(key).collect();
        inner.sort_unstable();
        for &(_, _, k) in &inner {
            if picks.len() == d {
                break;
            }
            consider(k, &mut picks);
        }
    }
    if picks.is_empty() {
        dead.truncate(d);
        return dead;
    }
    picks
}

/// A key whose ascending order is `x`'s descending order under
/// [`f64::total_cmp`] (its bits made monotone, as `total_cmp` does, then
/// complemented).
fn descending(x: f64) -> u64 {
    let bits = x.to_bits();
    let monotone = if bits >> 63 == 1 {
        !bits
    } else {
        bits | 1 << 63
    };
    !monotone
}

/// One step when no edge can leave the start: stop if the car can, otherwise
/// the slowest control (straight, full left, full right or the last one) that
/// drives farthest before anything stops it, ties to the most clearance.
fn fallback(input: &PlanInput<'_>, car: &Car, nodes_expanded: usize) -> Plan {
    let (start, world) = (input.pose, input.world);
    let v = car.v_min.max(0.0).min(car.v_max.max(0.0));
    let last = input.last_control;
    let options = [
        Control { v, phi: 0.0 },
        Control {
            v,
            phi: car.phi_max,
        },
        Control {
            v,
            phi: -car.phi_max,
        },
        Control {
            v,
            phi: if last.phi.is_nan() {
                0.0
            } else {
                last.phi.clamp(-car.phi_max.abs(), car.phi_max.abs())
            },
        },
    ];
    let mut best: Option<(Control, crate::world::Drive, f64)> = None;
    for control in options {
        let drive = world.drive(start, control, car.dt, car.wheelbase);
        let room = world.clearance(drive.end.position());
        let better = match &best {
            None => true,
            Some((_, b, r)) => drive.time > b.time || (drive.time == b.time && room > *r),
        };
        if better {
            best = Some((control, drive, room));
        }
        if v == 0.0 {
            break;
        }
    }
    let (control, drive, _) = best.expect("at least one option is tried");
    Plan {
        controls: vec![control],
        chosen: vec![start, drive.end],
        chosen_index: None,
        candidates: Vec::new(),
        scores: Vec::new(),
        removal_rates: Vec::new(),
        guesses: Vec::new(),
        evaluations: 0,
        nodes_expanded,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uncertainty::NEVER;

    #[test]
    fn the_paper_rules_read_none_of_the_tuned_only_settings() {
        // The weights and the guess size are the tuned variant's: each one
        // changes the tuned rules and none changes the paper's (whose guesses
        // take the tree's node count instead).
        let config = Config::default();
        let base = PlannerSettings::from_config(&config);
        let changes: [fn(&mut PlannerSettings); 5] = [
            |s| s.weight_uncertainty += 1.0,
            |s| s.weight_frechet += 1.0,
            |s| s.weight_hull += 1.0,
            |s| s.weight_separation += 1.0,
            |s| s.guess_nodes += 1,
        ];
        let with = |variant, change: Option<fn(&mut PlannerSettings)>| {
            let mut s = PlannerSettings { variant, ..base };
            if let Some(change) = change {
                change(&mut s);
            }
            VariantRules::resolve(&s, &config)
        };
        for (k, &change) in changes.iter().enumerate() {
            let tuned = PlannerVariant::Tuned;
            assert_ne!(with(tuned, Some(change)), with(tuned, None), "change {k}");
            let paper = PlannerVariant::Paper;
            assert_eq!(with(paper, Some(change)), with(paper, None), "change {k}");
        }
        let paper = with(PlannerVariant::Paper, None);
        assert_eq!(paper.guess_nodes, base.nodes);
        assert!(!paper.root_extremes && paper.candidates == CandidateRule::RandomLeaves);
        assert!(with(PlannerVariant::Tuned, None).root_extremes);
    }

    #[test]
    fn descending_keys_order_as_total_cmp_reversed() {
        let values = [
            f64::NEG_INFINITY,
            -1e300,
            -1.0,
            -f64::MIN_POSITIVE,
            -1e-310,
            -0.0,
            0.0,
            1e-310,
            f64::MIN_POSITIVE,
            0.5,
            1.0,
            1e300,
            f64::INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        for a in values {
            for b in values {
                assert_eq!(
                    descending(a).cmp(&descending(b)),
                    b.total_cmp(&a),
                    "{a} {b}"
                );
            }
        }
    }

    #[test]
    fn memoised_etas_are_the_formula_bit_for_bit() {
        // Gaps on and off the instant grid, never scanned, negative, NaN,
        // more distinct gaps than the memo has slots (so slots are reused),
        // a map shorter than the grid, and tau changing between calls.
        let mut lasts: Vec<f64> = (0..3000).map(|k| k as f64 * 0.125).collect();
        lasts.extend([NEVER, 400.0, 375.3, f64::NAN, -0.0, 1e300]);
        let map = ScanMap { last_scan: lasts };
        for (time, tau) in [(400.0, 20.0), (400.0, 7.5), (375.25, 20.0), (400.0, 20.0)] {
            for _ in 0..2 {
                let got = agent_etas(&map, map.last_scan.len() + 5, time, tau);
                for (c, g) in got.iter().enumerate() {
                    let want = map
                        .last_scan
                        .get(c)
                        .map_or(1.0, |&last| crate::uncertainty::eta(time, last, tau));
                    assert_eq!(g.to_bits(), want.to_bits(), "cell {c}, t {time}, tau {tau}");
                }
            }
        }
    }
}
