//! The stepping core: all agents advance in one call, then sensing, targets,
//! contacts, maps, rewards and metrics are updated (SPEC sections 1-6).
//!
//! The [`Simulator`] is the world: it steps the cars, the scans, the targets
//! and the maps, and measures what each agent did. The task's rules (the
//! reward terms, the rewards and the end of an episode) are in [`task`]; the
//! checks of loaded snapshots in `snapshot`.
//!
//! Within a step each agent's arc is sampled at `scan_substeps` instants evenly
//! spaced in time; scans, detections and contacts happen at those instants, in
//! time order, so a fast agent does not skip cells and a cell scanned twice in
//! a step is rewarded for the uncertainty that regrew in between.

use std::sync::Arc as Shared;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use crate::action::AgentAction;
use crate::action::{ActionDecoder, Actions};
use crate::config::{Config, MapSharing};
use crate::dynamics::{yaw_rate, Arc, Control, Pose};
use crate::error::{CoreError, Result};
use crate::geometry::Vec2;
use crate::grid::Grid;
use crate::metrics::Metrics;
use crate::perception::{perceive_into, Noise, Perceived};
use crate::planner::{self, Plan, PlanInput, PlannerSettings};
use crate::prior::{cluster_centres, clustered_targets, prior_map};
use crate::rng::{stream, stream_at, Stream};
use crate::spawn::{start_poses, target_positions};
use crate::targets::Motion;
use crate::uncertainty::{EtaTable, ScanMap, NEVER};
use crate::world::{Drive, World};

mod memory;
mod snapshot;
pub mod task;

pub use memory::{MemoryPart, StepScratch};
pub use task::RewardTerms;

/// Controls may exceed their range by this (relative) rounding slack; they are clamped.
const CONTROL_SLACK: f64 = 1e-9;

/// What one step produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepOutcome {
    /// Per agent, after `reward_mode`.
    pub rewards: Vec<f64>,
    /// Per agent, the agent's own terms.
    pub terms: Vec<RewardTerms>,
    /// New agent-agent contacts of each agent.
    pub agent_collisions: Vec<u32>,
    /// 1 when the agent's arc ran into a wall or obstacle.
    pub obstacle_collisions: Vec<u32>,
    /// `(agent, target)` pairs detected in this step, each once.
    pub detections: Vec<(usize, usize)>,
    /// Whether each agent's control came from the IDC planner.
    pub used_planner: Vec<bool>,
}

/// The plan an agent on the planner is following.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ActivePlan {
    controls: Vec<Control>,
    /// Steps of it already driven.
    done: usize,
}

/// Reused buffers of the step (not part of the state). Nothing in them
/// carries from one step to the next, so the vector env lends every
/// sub-environment a thread steps the same one ([`StepScratch`]).
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// `(agent, first cell, end cell)`: the scans of the current instant, one
    /// run of a row of cells at a time, agent by agent.
    scan_runs: Vec<(usize, usize, usize)>,
    scanners_of_cell: Vec<u32>,
    removed_of_cell: Vec<f64>,
    /// `(target, agent)` detections of the current instant.
    hits: Vec<(usize, usize)>,
    detectors_of_target: Vec<u32>,
    detected_this_step: Vec<bool>,
    /// Agent positions at every sensing instant of the step.
    samples: Vec<Vec2>,
    /// Each agent's arc and drive of the step.
    arcs: Vec<Arc>,
    drives: Vec<Drive>,
    /// Each agent's heading after the last step, its bits with their sine
    /// and cosine, where the drive had them ([`Simulator::heading_sin_cos`]).
    headings: Vec<Option<(u64, f64, f64)>>,
    /// Each agent's uncertainty removed and target strength earned in the step.
    removed: Vec<f64>,
    strength: Vec<f64>,
}

/// The whole state of an episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Simulator {
    /// Stored as JSON: the compact binary format cannot read the tagged
    /// obstacle enum back (the world's obstacles are stored likewise).
    /// Held in place, not shared behind an `Arc` as the decoder is: the
    /// observation writer's loops read its fields, and through a pointer
    /// they are read again after every write (0.5 % more instructions a step).
    #[serde(with = "config_as_json")]
    config: Config,
    grid: Grid,
    started: bool,
    seed: u64,
    step: usize,
    poses: Vec<Pose>,
    /// The controls applied in the last step.
    controls: Vec<Control>,
    targets: Vec<Vec2>,
    /// The cluster centres of the `hotspots` scenario (empty without clusters).
    hotspots: Vec<Vec2>,
    /// The prior map, probability of a target per cell (derived from the
    /// centres, not stored; a flat one is shared by clones).
    #[serde(skip)]
    prior: Shared<[f64]>,
    /// The motion of moving targets (`None` for static targets; boxed, so
    /// that static ones do not hold its room).
    motion: Option<Box<Motion>>,
    global: ScanMap,
    /// `U_i`; unused (empty) under `map_sharing = "global"`.
    agent_maps: Vec<ScanMap>,
    /// Last detection time of each target by anyone.
    target_last: Vec<f64>,
    /// `[i * m + k]`: last detection of target `k` by agent `i`.
    agent_target_last: Vec<f64>,
    /// `[i * n + j]`, `i < j`: the pair is in contact.
    contacts: Vec<bool>,
    perceived: Vec<Vec<Perceived>>,
    metrics: Metrics,
    perception_rng: ChaCha8Rng,
    detection_rng: ChaCha8Rng,
    /// One planner stream per agent, so plans never depend on planning order.
    planner_rngs: Vec<ChaCha8Rng>,
    /// The plan each agent on the planner is following.
    active_plans: Vec<Option<ActivePlan>>,
    /// The latest decision of each agent, for inspection and drawing.
    last_plans: Vec<Option<Box<Plan>>>,
    /// The episode's obstacles (generated per episode with `clutter_count`),
    /// stored as JSON like the config (after the fields whose byte layout
    /// the untrusted-state tests read); the area comes from the config.
    #[serde(with = "obstacles_as_json")]
    world: World,
    #[serde(skip)]
    scratch: Scratch,
    /// Cell `eta` by whole instants (derived from the config, not stored).
    #[serde(skip)]
    eta_table: EtaTable,
    /// Target strength by whole instants (`tau_target`).
    #[serde(skip)]
    target_table: EtaTable,
    /// Reads the agents' normalised actions (derived from the config, not
    /// stored; shared like it).
    #[serde(skip)]
    decoder: Shared<ActionDecoder>,
}

impl Simulator {
    /// Builds a simulator; the config is validated and a trial placement checks
    /// that agents and targets fit. `reset` must be called before `step`.
    pub fn new(config: Config) -> Result<Self> {
        config.validate()?;
        let world = World::new(config.width, config.height, config.obstacles.clone());
        let grid = Grid::new(config.width, config.height, config.grid[0], config.grid[1]);
        let (n, m, cells) = (config.n_agents, config.n_targets, grid.len());
        let agent_maps = match config.map_sharing {
            MapSharing::Global => Vec::new(),
            _ => vec![ScanMap::new(cells); n],
        };
        let mut sim = Simulator {
            world,
            grid,
            started: false,
            seed: 0,
            step: 0,
            poses: Vec::new(),
            controls: vec![Control::default(); n],
            targets: Vec::new(),
            hotspots: Vec::new(),
            prior: Shared::default(),
            motion: None,
            global: ScanMap::new(cells),
            agent_maps,
            target_last: vec![NEVER; m],
            agent_target_last: vec![NEVER; n * m],
            contacts: vec![false; n * n],
            perceived: vec![Vec::new(); n],
            metrics: Metrics::new(cells, n, m, 1.0, 1, 1.0),
            perception_rng: stream(0, Stream::Perception),
            detection_rng: stream(0, Stream::Detection),
            planner_rngs: Vec::new(),
            active_plans: vec![None; n],
            last_plans: vec![None; n],
            scratch: Scratch::default(),
            eta_table: EtaTable::default(),
            target_table: EtaTable::default(),
            decoder: Shared::new(ActionDecoder::of(&config)),
            config,
        };
        sim.reset(0)?;
        sim.started = false;
        Ok(sim)
    }

    /// Starts a new episode; `seed` alone determines everything random in it.
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        if !crate::layout::is_generated(&self.config) {
            return self.reset_in_world(seed);
        }
        // The episode's own obstacles first: starts and targets are placed among them.
        let obstacles = crate::layout::episode_obstacles(&self.config, seed)?;
        let world = World::new(self.config.width, self.config.height, obstacles);
        let previous = std::mem::replace(&mut self.world, world);
        let result = self.reset_in_world(seed);
        if result.is_err() {
            // A rejected reset changes nothing (the rest fails before any change).
            self.world = previous;
        }
        result
    }

    /// [`Simulator::reset`] in the current world.
    fn reset_in_world(&mut self, seed: u64) -> Result<()> {
        let poses = start_poses(&self.config, &self.world, &mut stream(seed, Stream::Spawn))?;
        let (hotspots, targets) = if self.config.hotspot_clusters > 0 {
            let (cfg, world) = (&self.config, &self.world);
            let centres = cluster_centres(cfg, world, &mut stream(seed, Stream::Hotspots))?;
            let targets =
                clustered_targets(cfg, world, &centres, &mut stream(seed, Stream::Targets))?;
            (centres, targets)
        } else {
            let targets = target_positions(
                &self.config,
                &self.world,
                &mut stream(seed, Stream::Targets),
            )?;
            (Vec::new(), targets)
        };
        let motion = Motion::new(&self.config, &self.world, &targets, seed)?;
        let n = self.config.n_agents;
        self.seed = seed;
        self.started = true;
        self.step = 0;
        self.poses = poses;
        self.targets = targets;
        if !(hotspots.is_empty() && self.hotspots.is_empty() && !self.prior.is_empty()) {
            self.prior = prior_map(&self.config, &self.world, &self.grid, &hotspots).into();
        }
        self.hotspots = hotspots;
        self.motion = motion.map(Box::new);
        self.controls.fill(Control::default());
        self.global.reset();
        self.agent_maps.iter_mut().for_each(ScanMap::reset);
        self.target_last.fill(NEVER);
        self.agent_target_last.fill(NEVER);
        let cfg = &self.config;
        let instant = cfg.dt / cfg.scan_substeps as f64;
        if self.eta_table.is_empty() {
            (self.eta_table, self.target_table) = EtaTable::pair(instant, cfg.tau, cfg.tau_target);
        }
        self.metrics = Metrics::new(
            self.grid.len(),
            n,
            cfg.n_targets,
            instant,
            cfg.scan_substeps,
            cfg.tau,
        );
        self.perception_rng = stream(seed, Stream::Perception);
        self.detection_rng = stream(seed, Stream::Detection);
        self.planner_rngs = (0..n)
            .map(|i| stream_at(seed, Stream::Planner as u64 + i as u64))
            .collect();
        self.active_plans.fill(None);
        self.last_plans.fill(None);
        let positions: Vec<Vec2> = self.poses.iter().map(Pose::position).collect();
        for i in 0..n {
            for j in i + 1..n {
                self.contacts[i * n + j] = self.in_contact(positions[i], positions[j]);
            }
        }
        // The sensors are on from the start: scan and detect at t = 0.
        let mut ignored = (vec![0.0; n], vec![0.0; n], Vec::new());
        self.prepare_scratch();
        self.scan_at(0, &positions, &mut ignored.0);
        self.detect_at(0.0, &positions, &mut ignored.1, &mut ignored.2);
        self.update_perception();
        Ok(())
    }

    /// Advances every agent by `dt` with its `(v, phi)` control. A rejected call
    /// changes nothing.
    pub fn step(&mut self, controls: &[Control]) -> Result<StepOutcome> {
        let actions: Vec<AgentAction> = controls.iter().map(|&c| AgentAction::Control(c)).collect();
        self.step_actions(&actions)
    }

    /// Advances every agent by `dt`: agents with [`AgentAction::Planner`] follow
    /// their IDC plan (replanned when it runs out, after `replan_every` steps,
    /// or when its next step would hit something), the others drive their
    /// control. Dynamics, sensing and rewards are the same for both. A
    /// rejected call changes nothing.
    pub fn step_actions(&mut self, actions: &[AgentAction]) -> Result<StepOutcome> {
        self.check_can_step()?;
        let mut controls = self.checked_controls(actions)?;
        let used_planner: Vec<bool> = actions
            .iter()
            .map(|a| matches!(a, AgentAction::Planner))
            .collect();
        self.follow_plans(&used_planner, &mut controls);
        let mut out = self.advance(controls)?;
        for (i, &planned) in used_planner.iter().enumerate() {
            if planned {
                self.metrics.planner_steps[i] += 1;
            }
        }
        out.used_planner = used_planner;
        Ok(out)
    }

    /// Advances every agent by `dt` with its normalised action (one row per
    /// agent, read as `action_mode` and `clip_actions` say). The error of a
    /// bad action names the agent (`action of 'agent_3' is out of range:
    /// ...`) and the allowed values; a rejected call changes nothing.
    pub fn step_normalised(&mut self, actions: Actions<'_>) -> Result<StepOutcome> {
        self.check_can_step()?;
        let decoded = self.decode(actions)?;
        self.step_actions(&decoded)
    }

    /// Every agent's normalised action decoded (what
    /// [`Simulator::step_normalised`] drives), or the error of the first bad one.
    pub fn decode(&self, actions: Actions<'_>) -> Result<Vec<AgentAction>> {
        let lead = [("n_agents", self.config.n_agents)];
        self.decoder.decode_all(actions, &lead, |i, why| {
            CoreError::InvalidAction(format!("action of 'agent_{i}' {why}"))
        })
    }

    /// The decoder of this config's actions.
    pub fn decoder(&self) -> &ActionDecoder {
        &self.decoder
    }

    /// Fills in the controls of agents on the planner, planning (in parallel,
    /// each agent from its own stream) for those whose plan needs renewing.
    fn follow_plans(&mut self, on_planner: &[bool], controls: &mut [Control]) {
        if !on_planner.contains(&true) {
            // Nobody plans: only drop the plans of agents that left the planner.
            self.active_plans.fill(None);
            return;
        }
        let cfg = &self.config;
        let settings = PlannerSettings::from_config(cfg);
        let (dt, wheelbase) = (cfg.dt, cfg.wheelbase);
        let needs_plan: Vec<usize> = (0..cfg.n_agents)
            .filter(|&i| on_planner[i])
            .filter(|&i| match &self.active_plans[i] {
                None => true,
                Some(p) => {
                    p.done >= p.controls.len()
                        || p.done >= settings.replan_every
                        || !self
                            .world
                            .arc_is_free(self.poses[i], p.controls[p.done], dt, wheelbase)
                }
            })
            .collect();
        let this = &*self;
        let plan_one = |&i: &usize| {
            let mut rng = this.planner_rngs[i].clone();
            let input = this.plan_input_of(i);
            (i, planner::plan(&input, &settings, &mut rng), rng)
        };
        let decisions: Vec<(usize, Plan, ChaCha8Rng)> = if needs_plan.len() > 1 {
            needs_plan.par_iter().map(plan_one).collect()
        } else {
            needs_plan.iter().map(plan_one).collect()
        };
        for (i, plan, rng) in decisions {
            self.planner_rngs[i] = rng;
            self.active_plans[i] = Some(ActivePlan {
                controls: plan.controls.clone(),
                done: 0,
            });
            self.last_plans[i] = Some(Box::new(plan));
        }
        for i in 0..self.config.n_agents {
            if !on_planner[i] {
                // Leaving the planner drops the plan: coming back starts afresh.
                self.active_plans[i] = None;
                continue;
            }
            let active = self.active_plans[i].as_mut().expect("planned above");
            controls[i] = active.controls[active.done];
            active.done += 1;
        }
    }

    /// The physics of one step with validated controls.
    fn advance(&mut self, controls: Vec<Control>) -> Result<StepOutcome> {
        let cfg = &self.config;
        let (n, k, dt, wheelbase) = (cfg.n_agents, cfg.scan_substeps, cfg.dt, cfg.wheelbase);
        // The step's own lists are the scratch's, reused from step to step.
        let mut arcs = std::mem::take(&mut self.scratch.arcs);
        arcs.clear();
        arcs.extend((0..n).map(|i| {
            let (pose, control) = (self.poses[i], controls[i]);
            let omega = yaw_rate(control, wheelbase);
            Arc::with_parts(pose, control.v, omega, self.heading_sin_cos(i))
        }));
        let mut drives = std::mem::take(&mut self.scratch.drives);
        drives.clear();
        let mut headings = std::mem::take(&mut self.scratch.headings);
        headings.clear();
        drives.extend(arcs.iter().map(|arc| {
            let (drive, sin_cos) = self.world.drive_arc_sin_cos(arc, dt);
            headings.push(sin_cos.map(|(sin, cos)| (drive.end.theta.to_bits(), sin, cos)));
            drive
        }));
        self.prepare_scratch();
        let mut out = StepOutcome {
            rewards: Vec::new(), // set by assign_rewards
            terms: vec![RewardTerms::default(); n],
            agent_collisions: vec![0; n],
            obstacle_collisions: vec![0; n],
            detections: Vec::new(),
            used_planner: Vec::new(), // set by the caller
        };
        let mut removed = std::mem::take(&mut self.scratch.removed);
        removed.clear();
        removed.resize(n, 0.0);
        let mut strength = std::mem::take(&mut self.scratch.strength);
        strength.clear();
        strength.resize(n, 0.0);
        // samples[s * n + i]: agent i at instant s + 1 of this step; a blocked
        // agent waits at its stop point.
        let mut samples = std::mem::take(&mut self.scratch.samples);
        samples.clear();
        samples.resize(k * n, Vec2::zeros());
        let spacing = dt / k as f64;
        for (i, (arc, drive)) in arcs.iter().zip(&drives).enumerate() {
            for (s, p) in arc.positions_every(spacing, k).enumerate() {
                let last_or_stopped = s + 1 == k || spacing * (s + 1) as f64 >= drive.time;
                samples[s * n + i] = if last_or_stopped {
                    drive.end.position()
                } else {
                    p
                };
            }
        }
        if let Some(motion) = self.motion.as_mut() {
            motion.begin_step(&self.config);
        }
        // Moving targets advance this far before each instant's detections.
        let target_move = self.config.target_speed * spacing;
        for s in 0..k {
            let positions = &samples[s * n..(s + 1) * n];
            let instant = (self.step * k + s + 1) as u64;
            let t = self.instant_time(instant);
            self.scan_at(instant, positions, &mut removed);
            if let Some(motion) = self.motion.as_mut() {
                motion.advance(&self.config, &self.world, &mut self.targets, target_move);
            }
            self.detect_at(t, positions, &mut strength, &mut out.detections);
            self.count_contacts(positions, &mut out.agent_collisions);
        }
        if let Some(motion) = self.motion.as_mut() {
            motion.end_step(&self.targets);
        }
        self.scratch.samples = samples;
        for (i, drive) in drives.iter().enumerate() {
            self.metrics.distance[i] += controls[i].v.abs() * drive.time;
            if drive.blocked {
                out.obstacle_collisions[i] = 1;
                self.metrics.obstacle_collisions += 1;
            }
            self.poses[i] = drive.end;
        }
        self.controls = controls;
        self.step += 1;
        let t1 = self.time();
        self.finish_metrics(t1);
        self.update_perception();
        self.share_perceived_footprints(t1);
        task::assign_rewards(&self.config, &removed, &strength, &mut out);
        let s = &mut self.scratch;
        (s.arcs, s.drives, s.removed, s.strength) = (arcs, drives, removed, strength);
        s.headings = headings;
        Ok(out)
    }

    fn check_can_step(&self) -> Result<()> {
        if !self.started {
            return Err(CoreError::State("step() called before reset()".into()));
        }
        if self.is_done() {
            return Err(CoreError::State(format!(
                "the episode has ended (step {} of max_steps = {}{}); call reset()",
                self.step,
                self.config.max_steps,
                if self.is_terminated() {
                    ", every target detected"
                } else {
                    ""
                },
            )));
        }
        Ok(())
    }

    /// Rejects malformed controls; clamps rounding slack at the range ends.
    /// Agents on the planner get a placeholder, filled in by `follow_plans`.
    fn checked_controls(&self, actions: &[AgentAction]) -> Result<Vec<Control>> {
        let cfg = &self.config;
        if actions.len() != cfg.n_agents {
            return Err(CoreError::InvalidAction(format!(
                "expected {} actions (one per agent), got {}",
                cfg.n_agents,
                actions.len()
            )));
        }
        let slack_v = CONTROL_SLACK * cfg.v_max.max(1.0);
        let slack_phi = CONTROL_SLACK * cfg.phi_max.max(1.0);
        actions
            .iter()
            .enumerate()
            .map(|(i, action)| {
                let AgentAction::Control(c) = action else {
                    return Ok(Control::default());
                };
                let v_ok = c.v >= cfg.v_min - slack_v && c.v <= cfg.v_max + slack_v;
                let phi_ok = c.phi.abs() <= cfg.phi_max + slack_phi;
                if !(v_ok && phi_ok) {
                    return Err(CoreError::InvalidAction(format!(
                        "agent {i}: control (v = {}, phi = {}) outside v in [{}, {}] m/s, phi in [-{}, {}] rad",
                        c.v, c.phi, cfg.v_min, cfg.v_max, cfg.phi_max, cfg.phi_max
                    )));
                }
                Ok(Control {
                    v: c.v.clamp(cfg.v_min, cfg.v_max),
                    phi: c.phi.clamp(-cfg.phi_max, cfg.phi_max),
                })
            })
            .collect()
    }

    fn prepare_scratch(&mut self) {
        let (cells, n, m) = (self.grid.len(), self.config.n_agents, self.config.n_targets);
        let s = &mut self.scratch;
        if s.scanners_of_cell.len() != cells {
            s.scanners_of_cell = vec![0; cells];
            s.removed_of_cell = vec![0.0; cells];
        }
        if s.detectors_of_target.len() != m {
            s.detectors_of_target = vec![0; m];
        }
        s.detected_this_step.clear();
        s.detected_this_step.resize(n * m, false);
    }

    fn in_contact(&self, a: Vec2, b: Vec2) -> bool {
        (a - b).norm() < self.config.collision_distance
    }

    /// Scans at instant `t`: each scanned cell's uncertainty just before the scan
    /// is shared among the agents that scanned it and added to `removed`.
    fn scan_at(&mut self, instant: u64, positions: &[Vec2], removed: &mut [f64]) {
        let radius = self.config.sensor_radius;
        let t = self.instant_time(instant);
        let cells = self.grid.len() as f64;
        let mut runs = std::mem::take(&mut self.scratch.scan_runs);
        runs.clear();
        let scanners = &mut self.scratch.scanners_of_cell;
        for (i, &p) in positions.iter().enumerate() {
            let mut own_map = self.agent_maps.get_mut(i);
            self.grid.for_rows_within(p, radius, |run| {
                scanners[run.clone()].iter_mut().for_each(|n| *n += 1);
                if let Some(map) = own_map.as_mut() {
                    map.last_scan[run.clone()].fill(t);
                }
                runs.push((i, run.start, run.end));
            });
        }
        // The first scanner of a cell at this instant takes its eta, shared
        // among its scanners; each scanner earns its share.
        self.metrics.scan_runs(
            &runs,
            instant,
            t,
            cells,
            &mut self.global.last_scan,
            &mut self.scratch.scanners_of_cell,
            &mut self.scratch.removed_of_cell,
            removed,
        );
        self.scratch.scan_runs = runs;
    }

    /// Detects targets at instant `t`, sharing each one's strength among its detectors.
    fn detect_at(
        &mut self,
        t: f64,
        positions: &[Vec2],
        strength: &mut [f64],
        detections: &mut Vec<(usize, usize)>,
    ) {
        let m = self.targets.len();
        if m == 0 {
            return;
        }
        let (radius, p_detect) = (self.config.sensor_radius, self.config.detection_probability);
        let mut hits = std::mem::take(&mut self.scratch.hits);
        hits.clear();
        for (i, &p) in positions.iter().enumerate() {
            for_targets_within(p, &self.targets, radius, |k| {
                if p_detect < 1.0 && self.detection_rng.random::<f64>() >= p_detect {
                    return;
                }
                hits.push((k, i));
                self.scratch.detectors_of_target[k] += 1;
            });
        }
        for &(k, i) in &hits {
            let before = self.target_table.eta(t, self.target_last[k]);
            strength[i] += before / (self.scratch.detectors_of_target[k] as f64 * m as f64);
            self.agent_target_last[i * m + k] = t;
            if let Some(motion) = self.motion.as_mut() {
                motion.detected(i, k, self.targets[k]);
            }
            if !self.scratch.detected_this_step[i * m + k] {
                self.scratch.detected_this_step[i * m + k] = true;
                detections.push((i, k));
            }
        }
        for &(k, _) in &hits {
            self.scratch.detectors_of_target[k] = 0;
            self.target_last[k] = t;
            self.metrics.first_detection[k].get_or_insert(t);
        }
        self.scratch.hits = hits;
    }

    /// Counts a contact once, when a pair comes closer than `collision_distance`.
    fn count_contacts(&mut self, positions: &[Vec2], new_contacts: &mut [u32]) {
        let n = positions.len();
        for i in 0..n {
            for j in i + 1..n {
                let close = self.in_contact(positions[i], positions[j]);
                if close && !self.contacts[i * n + j] {
                    new_contacts[i] += 1;
                    new_contacts[j] += 1;
                    self.metrics.agent_collisions += 1;
                }
                self.contacts[i * n + j] = close;
            }
        }
    }

    fn finish_metrics(&mut self, t: f64) {
        let instant = (self.step * self.config.scan_substeps) as u64;
        let eta_sum = self.metrics.integrate_all(instant);
        self.metrics.elapsed = t;
        self.metrics.steps = self.step as u64;
        let mean_uncertainty = eta_sum / self.grid.len() as f64;
        let total_strength = self.total_target_strength();
        let coverage = self.metrics.coverage();
        let collisions = self.metrics.agent_collisions as f64;
        let series = &mut self.metrics.series;
        series.time.push(t);
        series.mean_uncertainty.push(mean_uncertainty);
        series.total_target_strength.push(total_strength);
        series.coverage.push(coverage);
        series.agent_collisions.push(collisions);
    }

    fn update_perception(&mut self) {
        let cfg = &self.config;
        let speeds: Vec<f64> = self.controls.iter().map(|c| c.v).collect();
        let noise = Noise {
            position: cfg.sigma,
            heading: cfg.sigma_heading,
            speed: cfg.sigma_speed,
        };
        let radius = cfg.perception_radius();
        perceive_into(
            &self.poses,
            &speeds,
            radius,
            noise,
            &mut self.perception_rng,
            &mut self.perceived,
        );
    }

    /// `map_sharing = "perceived"`: agent `i` marks the footprint of each
    /// neighbour it perceives, at the estimated position.
    fn share_perceived_footprints(&mut self, t: f64) {
        if self.config.map_sharing != MapSharing::Perceived {
            return;
        }
        let radius = self.config.sensor_radius;
        for (map, seen) in self.agent_maps.iter_mut().zip(&self.perceived) {
            for neighbour in seen {
                self.grid
                    .for_rows_within(neighbour.pose.position(), radius, |run| {
                        map.last_scan[run].fill(t)
                    });
            }
        }
    }

    // ----- read access -----

    pub fn config(&self) -> &Config {
        &self.config
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    pub fn is_started(&self) -> bool {
        self.started
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn step_count(&self) -> usize {
        self.step
    }

    /// Time at the current step, s.
    pub fn time(&self) -> f64 {
        self.instant_time((self.step * self.config.scan_substeps) as u64)
    }

    /// Time of sensing instant `instant` (`scan_substeps` instants per step).
    fn instant_time(&self, instant: u64) -> f64 {
        instant as f64 * self.config.dt / self.config.scan_substeps as f64
    }

    /// The episode has run its `max_steps` steps ([`task::is_truncated`]).
    pub fn is_truncated(&self) -> bool {
        task::is_truncated(&self.config, self.step)
    }

    /// Every target detected, with `terminate_on_all_detected` set; never at
    /// step 0 ([`task::is_terminated`]).
    pub fn is_terminated(&self) -> bool {
        task::is_terminated(&self.config, self.step, &self.metrics.first_detection)
    }

    pub fn is_done(&self) -> bool {
        self.is_truncated() || self.is_terminated()
    }

    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// `theta.sin_cos()` of agent `agent`'s heading: kept from the drive that
    /// ended there where it had them (the same function of the same bits).
    pub fn heading_sin_cos(&self, agent: usize) -> (f64, f64) {
        let theta = self.poses[agent].theta;
        match self.scratch.headings.get(agent) {
            Some(&Some((bits, sin, cos))) if bits == theta.to_bits() => (sin, cos),
            _ => theta.sin_cos(),
        }
    }

    pub fn controls(&self) -> &[Control] {
        &self.controls
    }

    pub fn targets(&self) -> &[Vec2] {
        &self.targets
    }

    /// The prior map: the probability of a target per cell, row-major from
    /// the bottom-left cell, summing to 1 (flat without hotspot clusters).
    pub fn prior(&self) -> &[f64] {
        &self.prior
    }

    /// The motion state of moving targets (`None` for static ones).
    pub fn target_motion(&self) -> Option<&Motion> {
        self.motion.as_deref()
    }

    /// Where agent `agent` knows target `target` to be: where it last detected
    /// it (a static target's position).
    pub fn known_target_position(&self, agent: usize, target: usize) -> Vec2 {
        match &self.motion {
            Some(motion) => motion.known_position(&self.config, agent, target),
            None => self.targets[target],
        }
    }

    /// The episode's hotspot cluster centres (empty without clusters).
    pub fn hotspots(&self) -> &[Vec2] {
        &self.hotspots
    }

    /// Whether the episode has a prior that is not flat (hotspot clusters).
    pub fn has_prior(&self) -> bool {
        !self.hotspots.is_empty()
    }

    /// Whether `agent` is following an IDC plan (it used the planner last step).
    pub fn is_planning(&self, agent: usize) -> bool {
        self.active_plans.get(agent).is_some_and(Option::is_some)
    }

    /// The latest IDC decision of `agent` (`None` before it first used the planner).
    pub fn last_plan(&self, agent: usize) -> Option<&Plan> {
        self.last_plans.get(agent).and_then(Option::as_deref)
    }

    /// What agent `agent` knows when it plans, as the IDC planner takes it
    /// ([`PlanInput`]): its true pose and last control, its own map `U_i`,
    /// the neighbours it perceives, the time, and the prior when the episode
    /// has hotspots. An error for an agent index out of range.
    pub fn plan_input(&self, agent: usize) -> Result<PlanInput<'_>> {
        if agent >= self.poses.len() || agent >= self.controls.len() {
            return Err(CoreError::InvalidAction(format!(
                "planner: agent index {agent} out of range (n_agents = {})",
                self.poses.len()
            )));
        }
        Ok(self.plan_input_of(agent))
    }

    /// [`Simulator::plan_input`] of an agent index known to be in range.
    fn plan_input_of(&self, agent: usize) -> PlanInput<'_> {
        PlanInput {
            config: &self.config,
            world: &self.world,
            grid: &self.grid,
            pose: self.poses[agent],
            last_control: self.controls[agent],
            map: self.agent_map(agent),
            perceived: self.perceived(agent),
            time: self.time(),
            prior: self.has_prior().then(|| self.prior()),
        }
    }

    pub fn perceived(&self, agent: usize) -> &[Perceived] {
        &self.perceived[agent]
    }

    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    /// `eta` of a cell of a map at the current time, from its last-scan time.
    pub fn cell_eta(&self, last: f64) -> f64 {
        self.eta_table.eta(self.time(), last)
    }

    /// The table behind [`Simulator::cell_eta`].
    pub fn eta_table(&self) -> &EtaTable {
        &self.eta_table
    }

    pub fn global_map(&self) -> &ScanMap {
        &self.global
    }

    /// Agent `i`'s own map `U_i` (the global map under perfect sharing).
    pub fn agent_map(&self, agent: usize) -> &ScanMap {
        self.agent_maps.get(agent).unwrap_or(&self.global)
    }

    /// Current strength of target `k` as seen globally.
    pub fn target_strength(&self, target: usize) -> f64 {
        self.target_table.eta(self.time(), self.target_last[target])
    }

    /// Strength of target `k` from agent `i`'s own detections, and whether it knows the target.
    pub fn known_target(&self, agent: usize, target: usize) -> Option<f64> {
        let last = match self.config.map_sharing {
            MapSharing::Global => self.target_last[target],
            _ => self.agent_target_last[agent * self.targets.len() + target],
        };
        (last > NEVER).then(|| self.target_table.eta(self.time(), last))
    }

    pub fn ever_detected(&self, target: usize) -> bool {
        self.target_last[target] > NEVER
    }

    pub fn total_target_strength(&self) -> f64 {
        (0..self.targets.len())
            .map(|k| self.target_strength(k))
            .sum()
    }

    /// The whole state as bytes (for pickling); [`Simulator::from_bytes`] reads it back.
    pub fn to_bytes(&self) -> Vec<u8> {
        postcard::to_allocvec(self).expect("the state always serialises")
    }

    /// Reads back [`Simulator::to_bytes`]. The bytes are untrusted (pickles):
    /// besides the sizes, every value must be one that stepping this config
    /// can produce (finite, poses and targets free points of the area, times
    /// not after the current time, controls and plans within the limits,
    /// counters within `max_steps`), or the state is refused.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let mut sim: Simulator =
            postcard::from_bytes(bytes).map_err(|e| CoreError::Serialization(e.to_string()))?;
        let c = &sim.config;
        let obstacles = std::mem::take(&mut sim.world.obstacles);
        sim.world = World::new(c.width, c.height, obstacles);
        (sim.eta_table, sim.target_table) =
            EtaTable::pair(c.dt / c.scan_substeps as f64, c.tau, c.tau_target);
        sim.decoder = Shared::new(ActionDecoder::of(c));
        sim.check_state().map_err(CoreError::Serialization)?;
        let c = &sim.config;
        sim.prior = prior_map(c, &sim.world, &sim.grid, &sim.hotspots).into();
        Ok(sim)
    }

    /// Uniform random controls inside the limits (for benchmarks and tests).
    pub fn random_controls<R: Rng>(&self, rng: &mut R) -> Vec<Control> {
        let cfg = &self.config;
        (0..cfg.n_agents)
            .map(|_| Control {
                v: rng.random_range(cfg.v_min..=cfg.v_max),
                phi: rng.random_range(-cfg.phi_max..=cfg.phi_max),
            })
            .collect()
    }
}

/// Calls `visit` with the index of every target not farther than `radius`
/// from `p`, in index order: those where `(p - target).norm() > radius`
/// fails, with nalgebra's `norm` of a 2-vector, `sqrt(dx * dx + dy * dy)`;
/// four targets at a time in AVX2 where the CPU has it (the same float64
/// operations on vectors).
#[inline]
fn for_targets_within(p: Vec2, targets: &[Vec2], radius: f64, mut visit: impl FnMut(usize)) {
    let m = targets.len();
    let mut k = 0;
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        while k + 4 <= m {
            // SAFETY: the CPU has AVX and AVX2, checked just above.
            let mut far = unsafe { avx2::farther(p, &targets[k..k + 4], radius) };
            while far != 0b1111 {
                let lane = (!far).trailing_zeros();
                visit(k + lane as usize);
                far |= 1 << lane;
            }
            k += 4;
        }
    }
    for (k, target) in targets.iter().enumerate().skip(k) {
        let (dx, dy) = (p.x - target.x, p.y - target.y);
        if (dx * dx + dy * dy).sqrt() > radius {
            continue;
        }
        visit(k);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use crate::geometry::Vec2;
    use std::arch::x86_64::*;

    /// Bit `j` set where target `j` of the four lies farther than `radius`
    /// from `p`. A `Vec2` is two `f64`, `x` then `y` (nalgebra's
    /// `Matrix<f64, U2, U1, ArrayStorage>` is `repr(C)` over `[[f64; 2]; 1]`),
    /// so the four are eight `f64` in a row.
    #[target_feature(enable = "avx,avx2")]
    pub(super) fn farther(p: Vec2, targets: &[Vec2], radius: f64) -> u32 {
        assert!(targets.len() >= 4);
        const _: () = assert!(std::mem::size_of::<Vec2>() == 16);
        let at = targets.as_ptr().cast::<f64>();
        // SAFETY: the four targets are eight f64 from `at` (above).
        let (a, b) = unsafe { (_mm256_loadu_pd(at), _mm256_loadu_pd(at.add(4))) };
        let me = _mm256_setr_pd(p.x, p.y, p.x, p.y);
        let (da, db) = (_mm256_sub_pd(me, a), _mm256_sub_pd(me, b));
        // (x0^2 + y0^2, x2^2 + y2^2, x1^2 + y1^2, x3^2 + y3^2), back in target order
        let sums = _mm256_hadd_pd(_mm256_mul_pd(da, da), _mm256_mul_pd(db, db));
        let squares = _mm256_permute4x64_pd::<0b11_01_10_00>(sums);
        let norm = _mm256_sqrt_pd(squares);
        _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(norm, _mm256_set1_pd(radius))) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_headings_are_the_sine_and_cosine_of_the_poses() {
        // Open field, obstacles and reversing: after every step each agent's
        // kept sine and cosine are `theta.sin_cos()` bit for bit, and most
        // steps keep them (the drive had them).
        let obstacles = Config::preset("cluttered").unwrap();
        for config in [
            Config::default(),
            Config {
                v_min: -2.0,
                n_agents: 9,
                ..obstacles
            },
        ] {
            let mut sim = Simulator::new(config).unwrap();
            sim.reset(5).unwrap();
            let mut rng = crate::rng::stream(5, Stream::Controls);
            let mut kept = 0;
            for _ in 0..300 {
                let controls = sim.random_controls(&mut rng);
                sim.step(&controls).unwrap();
                for (i, pose) in sim.poses().iter().enumerate() {
                    let (sin, cos) = pose.theta.sin_cos();
                    let got = sim.heading_sin_cos(i);
                    assert_eq!(
                        (got.0.to_bits(), got.1.to_bits()),
                        (sin.to_bits(), cos.to_bits())
                    );
                    kept += matches!(sim.scratch.headings[i], Some((b, _, _)) if b == pose.theta.to_bits())
                        as usize;
                }
            }
            assert!(kept > 300 * sim.config().n_agents / 2, "{kept}");
        }
    }

    #[test]
    fn targets_within_are_those_whose_norm_is_not_beyond_the_radius() {
        // Random targets about a point, some at exactly the radius, NaN and
        // infinite coordinates: the visited indices, in order, are those that
        // `(p - target).norm() > radius` keeps, for every count of targets.
        let mut draws = crate::rng::XorShift::new(0x2545_F491_4F6C_DD1D);
        let mut uniform = |lo: f64, hi: f64| draws.uniform(lo, hi);
        for round in 0..2000 {
            let p = Vec2::new(uniform(0.0, 150.0), uniform(0.0, 100.0));
            let radius = [20.0, 0.0, 3.0, 1e5][round % 4];
            let m = round % 23;
            let mut targets: Vec<Vec2> = (0..m)
                .map(|_| Vec2::new(uniform(-10.0, 160.0), uniform(-10.0, 110.0)))
                .collect();
            if m > 2 {
                targets[0] = p + Vec2::new(radius, 0.0);
                targets[1] = p - Vec2::new(0.0, radius);
                targets[2] = Vec2::new(f64::NAN, p.y);
            }
            if m > 5 {
                targets[5] = Vec2::new(f64::INFINITY, 1.0);
            }
            let mut got = Vec::new();
            for_targets_within(p, &targets, radius, |k| got.push(k));
            let want: Vec<usize> = (0..m)
                .filter(|&k| (p - targets[k]).norm() <= radius || (p - targets[k]).norm().is_nan())
                .collect();
            assert_eq!(got, want, "{p:?} {radius} {targets:?}");
        }
    }
}

/// Serialises the world's obstacles as a JSON string inside the binary state
/// (the area is the config's: `from_bytes` rebuilds the world).
mod obstacles_as_json {
    use crate::geometry::Obstacle;
    use crate::world::World;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(world: &World, s: S) -> Result<S::Ok, S::Error> {
        let text = serde_json::to_string(&world.obstacles).map_err(serde::ser::Error::custom)?;
        s.serialize_str(&text)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<World, D::Error> {
        let text = String::deserialize(d)?;
        let obstacles: Vec<Obstacle> =
            serde_json::from_str(&text).map_err(serde::de::Error::custom)?;
        Ok(World::new(0.0, 0.0, obstacles))
    }
}

/// Serialises the config as a JSON string inside the binary state.
mod config_as_json {
    use super::Config;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(config: &Config, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&config.to_json())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Config, D::Error> {
        let text = String::deserialize(d)?;
        Config::from_json(&text).map_err(serde::de::Error::custom)
    }
}
