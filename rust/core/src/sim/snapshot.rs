//! The validation of loaded snapshots: [`Simulator::from_bytes`] reads
//! untrusted bytes (pickles), and every value they hold must be one that
//! stepping their config can produce, or the state is refused.

use super::{Simulator, CONTROL_SLACK};
use crate::config::{MapSharing, TargetMotion};
use crate::dynamics::{Control, Pose};
use crate::grid::Grid;
use crate::prior::admissible;
use crate::uncertainty::NEVER;

/// Perceived values lie within this many standard deviations of the truth
/// (a normal draw from 53 random bits never comes near it).
const NOISE_DRAWS: f64 = 64.0;

impl Simulator {
    /// Every invariant of a stepped state, checked on a loaded one. The sizes
    /// come from the validated config, so their products cannot overflow.
    pub(super) fn check_state(&self) -> std::result::Result<(), String> {
        let c = &self.config;
        let (n, m, cells, k) = (c.n_agents, c.n_targets, c.n_cells(), c.scan_substeps);
        // The obstacles are those of the episode of the stored seed (generated
        // again to compare; the config's own without `clutter_count`).
        match crate::layout::episode_obstacles(c, self.seed) {
            Ok(obstacles) if obstacles == self.world.obstacles => {}
            Ok(_) => {
                return Err(format!(
                    "the {} obstacles are not the layout of seed {} under this config",
                    self.world.obstacles.len(),
                    self.seed
                ))
            }
            Err(e) => return Err(format!("the layout of seed {}: {e}", self.seed)),
        }
        if self.grid != Grid::new(c.width, c.height, c.grid[0], c.grid[1]) {
            return Err(format!(
                "the grid {:?} does not match the config's grid {:?} over {} x {} m",
                self.grid, c.grid, c.width, c.height
            ));
        }
        if self.step > c.max_steps || (!self.started && self.step != 0) {
            return Err(format!(
                "step {} outside [0, max_steps = {}]",
                self.step, c.max_steps
            ));
        }
        let t = self.time();
        for (what, len, want) in [
            ("poses", self.poses.len(), n),
            ("controls", self.controls.len(), n),
            ("targets", self.targets.len(), m),
            ("contacts", self.contacts.len(), n * n),
            ("perceived", self.perceived.len(), n),
            ("global map", self.global.last_scan.len(), cells),
            ("target detection times", self.target_last.len(), m),
            ("agent detection times", self.agent_target_last.len(), n * m),
            ("planner streams", self.planner_rngs.len(), n),
            ("active plans", self.active_plans.len(), n),
            ("last plans", self.last_plans.len(), n),
        ] {
            if len != want {
                return Err(format!("{len} {what}, the config needs {want}"));
            }
        }
        let maps = match c.map_sharing {
            MapSharing::Global => 0,
            _ => n,
        };
        if self.agent_maps.len() != maps
            || self.agent_maps.iter().any(|a| a.last_scan.len() != cells)
        {
            return Err(format!(
                "the agents' maps are not {maps} maps of {cells} cells"
            ));
        }
        let (w, h) = (c.width, c.height);
        let in_area = |p: &Pose, margin: f64| {
            p.x >= -margin
                && p.x <= w + margin
                && p.y >= -margin
                && p.y <= h + margin
                && p.theta > -std::f64::consts::PI
                && p.theta <= std::f64::consts::PI
        };
        for (i, p) in self.poses.iter().enumerate() {
            if !(in_area(p, 0.0) && self.world.is_free(p.position())) {
                return Err(format!(
                    "the pose of agent {i} ({}, {}, {}) is not a free point of the {w} x {h} m area with a heading in (-pi, pi]",
                    p.x, p.y, p.theta
                ));
            }
        }
        match (&self.motion, c.target_motion) {
            (None, TargetMotion::Static) => {}
            (Some(motion), motion_kind) if motion_kind != TargetMotion::Static => {
                motion.check(c, &self.world, &self.targets)?;
            }
            _ => {
                return Err(format!(
                    "the target motion state does not match target_motion = {:?}",
                    c.target_motion
                ))
            }
        }
        let clusters = c.hotspot_clusters;
        if self.hotspots.len() != clusters {
            return Err(format!(
                "{} hotspot centres, the config needs {clusters}",
                self.hotspots.len()
            ));
        }
        for (k, p) in self.hotspots.iter().enumerate() {
            if !admissible(c, &self.world, *p) {
                return Err(format!(
                    "hotspot centre {k} at ({}, {}) is not a free point of the area",
                    p.x, p.y
                ));
            }
        }
        for (k, p) in self.targets.iter().enumerate() {
            if !self.world.is_free(*p) {
                return Err(format!(
                    "target {k} at ({}, {}) is not a free point of the area",
                    p.x, p.y
                ));
            }
        }
        for (i, control) in self.controls.iter().enumerate() {
            if *control != Control::default() && !self.control_in_limits(control) {
                return Err(format!(
                    "the last control of agent {i} (v = {}, phi = {}) is outside the limits",
                    control.v, control.phi
                ));
            }
        }
        let scan_time_ok = |last: f64| last == NEVER || (last >= 0.0 && last <= t);
        let times = [
            ("the global map", &self.global.last_scan),
            ("target detections", &self.target_last),
            ("agent detections", &self.agent_target_last),
        ];
        let agent_maps = self
            .agent_maps
            .iter()
            .map(|map| ("an agent's map", &map.last_scan));
        for (what, values) in times.into_iter().chain(agent_maps) {
            if let Some(bad) = values.iter().find(|&&v| !scan_time_ok(v)) {
                return Err(format!(
                    "{what} holds the time {bad}, not a time in [0, {t}] s (or never)"
                ));
            }
        }
        for i in 0..n {
            if (0..=i).any(|j| self.contacts[i * n + j]) {
                return Err(format!(
                    "a contact of agent {i} with itself or a lower index"
                ));
            }
        }
        self.check_perceived()?;
        self.check_plans()?;
        self.metrics
            .check(&crate::metrics::Expected {
                cells,
                agents: n,
                targets: m,
                instant: c.dt / k as f64,
                substeps: k,
                tau: c.tau,
                step: self.step as u64,
                time: t,
                max_distance: self.step as f64 * c.dt * c.v_max,
                scanned: &self.global.last_scan,
                detected: &self.target_last,
            })
            .map_err(|why| format!("metrics: {why}"))
    }

    /// Controls as the step clamps them (plans carry the planner's draws,
    /// within rounding of the limits).
    fn control_in_limits(&self, control: &Control) -> bool {
        let c = &self.config;
        let slack_v = CONTROL_SLACK * c.v_max.max(1.0);
        let slack_phi = CONTROL_SLACK * c.phi_max.max(1.0);
        control.v >= c.v_min - slack_v
            && control.v <= c.v_max + slack_v
            && control.phi.abs() <= c.phi_max + slack_phi
    }

    /// Each agent perceives exactly the agents within `R` of it, once each,
    /// nearest first, at most a noise draw away from their true state.
    fn check_perceived(&self) -> std::result::Result<(), String> {
        let c = &self.config;
        let n = c.n_agents;
        let radius = c.perception_radius();
        // A normal draw never exceeds 64 standard deviations.
        let (reach, reach_speed) = (NOISE_DRAWS * c.sigma, NOISE_DRAWS * c.sigma_speed);
        let mut seen = vec![false; n];
        for (i, list) in self.perceived.iter().enumerate() {
            let me = self.poses[i].position();
            seen.fill(false);
            for p in list {
                let j = p.agent;
                let ok = j < n
                    && j != i
                    && !std::mem::replace(&mut seen[j], true)
                    && (self.poses[j].position() - me).norm() <= radius
                    && (p.pose.x - self.poses[j].x).abs() <= reach
                    && (p.pose.y - self.poses[j].y).abs() <= reach
                    && p.pose.theta > -std::f64::consts::PI
                    && p.pose.theta <= std::f64::consts::PI
                    && (p.speed - self.controls[j].v).abs() <= reach_speed
                    && p.distance == (p.pose.position() - me).norm();
                if !ok {
                    return Err(format!(
                        "agent {i} perceives agent {j} at ({}, {}, {}), speed {}, distance {}: not a perception of this state",
                        p.pose.x, p.pose.y, p.pose.theta, p.speed, p.distance
                    ));
                }
            }
            let within = (0..n)
                .filter(|&j| j != i && (self.poses[j].position() - me).norm() <= radius)
                .count();
            let sorted = list
                .windows(2)
                .all(|w| (w[0].distance, w[0].agent) < (w[1].distance, w[1].agent));
            if list.len() != within || !sorted {
                return Err(format!(
                    "agent {i} perceives {} agents out of order or not the {within} within R = {radius} m",
                    list.len()
                ));
            }
        }
        Ok(())
    }

    /// Plans hold controls within the limits and states inside the area
    /// (guesses start from perceived poses, so within the noise of it).
    fn check_plans(&self) -> std::result::Result<(), String> {
        let c = &self.config;
        let reach = NOISE_DRAWS * c.sigma;
        let poses_in = |states: &[Pose], margin: f64| {
            states.iter().all(|p| {
                p.x >= -margin
                    && p.x <= c.width + margin
                    && p.y >= -margin
                    && p.y <= c.height + margin
                    && p.theta > -std::f64::consts::PI
                    && p.theta <= std::f64::consts::PI
            })
        };
        for (i, active) in self.active_plans.iter().enumerate() {
            let Some(active) = active else { continue };
            let ok = !active.controls.is_empty()
                && active.done <= active.controls.len()
                && active.done <= c.replan_every
                && active.controls.iter().all(|u| self.control_in_limits(u))
                && self.last_plans[i].is_some();
            if !ok {
                return Err(format!(
                    "the plan agent {i} follows is empty, overrun or outside the limits"
                ));
            }
        }
        for (i, plan) in self.last_plans.iter().enumerate() {
            let Some(plan) = plan else { continue };
            let d = plan.candidates.len();
            let ok = !plan.controls.is_empty()
                && plan.controls.iter().all(|u| self.control_in_limits(u))
                && plan.chosen.len() == plan.controls.len() + 1
                && poses_in(&plan.chosen, 0.0)
                && plan
                    .candidates
                    .iter()
                    .all(|s| !s.is_empty() && poses_in(s, 0.0))
                && plan
                    .guesses
                    .iter()
                    .all(|s| !s.is_empty() && poses_in(s, reach))
                && plan.chosen_index.is_none_or(|k| k < d)
                && plan.scores.len() == d
                && plan.removal_rates.len() == d
                && plan
                    .scores
                    .iter()
                    .chain(&plan.removal_rates)
                    .all(|v| v.is_finite());
            if !ok {
                return Err(format!(
                    "the last plan of agent {i} has states outside the area, controls outside the limits or inconsistent sizes"
                ));
            }
        }
        Ok(())
    }
}
