//! The one config of the environment (SPEC sections 1-7). Defaults are the
//! paper's values where it gives one; every field is validated with a message
//! that names the field, the value and the allowed range.

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::geometry::Obstacle;

/// What an agent's own map `U_i` learns from (SPEC section 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapSharing {
    /// Its own scans only (the paper).
    None,
    /// Also the footprints of the neighbours it perceives, at their estimated positions.
    Perceived,
    /// Perfect communication: every agent's map is the global map.
    Global,
}

/// Who gets which reward (SPEC section 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardMode {
    Individual,
    Team,
}

/// How start poses are chosen (SPEC section 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpawnMode {
    /// Seeded random free poses at least `spawn_spacing` apart.
    Random,
    /// Evenly spread along the bottom edge, facing into the area.
    Edge,
    /// The poses in `start_poses`.
    Explicit,
}

/// Every parameter of the world, the agents, sensing, rewards and observations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub n_agents: usize,
    pub n_targets: usize,
    /// Area width in m (x extent).
    pub width: f64,
    /// Area height in m (y extent).
    pub height: f64,
    /// Uncertainty grid `(nx, ny)`.
    pub grid: [usize; 2],
    /// Step length in s.
    pub dt: f64,
    pub max_steps: usize,
    /// Speed range in m/s.
    pub v_min: f64,
    pub v_max: f64,
    /// Steering limit in rad.
    pub phi_max: f64,
    /// Wheelbase `L` in m.
    pub wheelbase: f64,
    /// Sensor radius `r` in m.
    pub sensor_radius: f64,
    /// Neighbour perception radius `R` in m; `None` means `sensor_radius`.
    pub neighbor_radius: Option<f64>,
    /// Standard deviation of perceived neighbour positions, m.
    pub sigma: f64,
    /// Standard deviation of perceived neighbour headings, rad.
    pub sigma_heading: f64,
    /// Standard deviation of perceived neighbour speeds, m/s.
    pub sigma_speed: f64,
    /// Agent centres closer than this are in contact, m.
    pub collision_distance: f64,
    /// Time constant of cell uncertainty, s.
    pub tau: f64,
    /// Time constant of target strength, s.
    pub tau_target: f64,
    /// Probability that a target within the sensor radius is detected at a scan.
    pub detection_probability: f64,
    pub map_sharing: MapSharing,
    pub reward_mode: RewardMode,
    /// Weight of the uncertainty-removed term.
    pub reward_uncertainty: f64,
    /// Weight of the target-strength-removed term.
    pub reward_target: f64,
    /// Penalty per agent-agent contact (subtracted).
    pub penalty_agent_collision: f64,
    /// Penalty per step that ran into a wall or obstacle (subtracted).
    pub penalty_obstacle_collision: f64,
    pub obstacles: Vec<Obstacle>,
    pub spawn: SpawnMode,
    /// Minimum distance between random start positions, m.
    pub spawn_spacing: f64,
    /// `[x, y, theta]` per agent, for `spawn = "explicit"`.
    pub start_poses: Vec<[f64; 3]>,
    /// Sensing and contact checks per step, evenly spaced in time along the arc.
    pub scan_substeps: usize,
    /// Neighbour slots in each observation.
    pub obs_neighbors: usize,
    /// End the episode (termination) once every target has been detected.
    pub terminate_on_all_detected: bool,
    /// Resolution of `render_rgb`.
    pub pixels_per_meter: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            n_agents: 6,
            n_targets: 8,
            width: 150.0,
            height: 100.0,
            grid: [20, 10],
            dt: 0.5,
            max_steps: 400,
            v_min: 0.0,
            v_max: 5.0,
            phi_max: 0.6,
            wheelbase: 2.5,
            sensor_radius: 20.0,
            neighbor_radius: None,
            sigma: 0.0,
            sigma_heading: 0.0,
            sigma_speed: 0.0,
            collision_distance: 2.0,
            tau: 10.0,
            tau_target: 10.0,
            detection_probability: 1.0,
            map_sharing: MapSharing::None,
            reward_mode: RewardMode::Individual,
            reward_uncertainty: 1.0,
            reward_target: 1.0,
            penalty_agent_collision: 0.1,
            penalty_obstacle_collision: 0.1,
            obstacles: Vec::new(),
            spawn: SpawnMode::Random,
            spawn_spacing: 5.0,
            start_poses: Vec::new(),
            scan_substeps: 4,
            obs_neighbors: 5,
            terminate_on_all_detected: false,
            pixels_per_meter: 4.0,
        }
    }
}

/// Names accepted by [`Config::preset`].
pub const PRESET_NAMES: [&str; 2] = ["default", "obstacles"];

const MAX_AGENTS: usize = 256;
const MAX_TARGETS: usize = 256;
const MAX_CELLS: usize = 1 << 16;
const MAX_SUBSTEPS: usize = 32;
const MAX_IMAGE_PIXELS: f64 = 16.0e6;

impl Config {
    /// A named scenario: `"default"` (the paper's open field) or `"obstacles"`
    /// (the same field with a few circles and convex polygons).
    pub fn preset(name: &str) -> Result<Config> {
        match name {
            "default" => Ok(Config::default()),
            "obstacles" => Ok(Config {
                obstacles: vec![
                    Obstacle::circle([40.0, 65.0], 8.0),
                    Obstacle::circle([110.0, 30.0], 10.0),
                    Obstacle::rect([70.0, 45.0], [85.0, 80.0]),
                    Obstacle::polygon(vec![[20.0, 15.0], [45.0, 20.0], [30.0, 35.0]]),
                    Obstacle::polygon(vec![
                        [115.0, 70.0],
                        [130.0, 65.0],
                        [138.0, 80.0],
                        [122.0, 88.0],
                    ]),
                ],
                ..Config::default()
            }),
            other => Err(CoreError::config(
                "preset",
                format!("{other:?}"),
                format!("one of {PRESET_NAMES:?}"),
            )),
        }
    }

    /// Parses a JSON object (unknown fields rejected, missing fields default)
    /// and validates it.
    pub fn from_json(text: &str) -> Result<Config> {
        let mut parser = serde_json::Deserializer::from_str(text);
        let config: Config = serde_path_to_error::deserialize(&mut parser).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            if field.is_empty() || field == "." {
                CoreError::ConfigParse(inner.to_string())
            } else {
                CoreError::ConfigParse(format!("field `{field}`: {inner}"))
            }
        })?;
        config.validate()?;
        Ok(config)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a Config always serialises")
    }

    /// The neighbour perception radius `R`.
    pub fn perception_radius(&self) -> f64 {
        self.neighbor_radius.unwrap_or(self.sensor_radius)
    }

    pub fn n_cells(&self) -> usize {
        self.grid[0] * self.grid[1]
    }

    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<()> {
        int_in("n_agents", self.n_agents, 1, MAX_AGENTS)?;
        int_in("n_targets", self.n_targets, 0, MAX_TARGETS)?;
        positive("width", self.width)?;
        positive("height", self.height)?;
        for (name, count) in [
            ("grid[0] (nx)", self.grid[0]),
            ("grid[1] (ny)", self.grid[1]),
        ] {
            int_in(name, count, 1, 4096)?;
        }
        if self.n_cells() > MAX_CELLS {
            return Err(CoreError::config(
                "grid",
                format!("{:?}", self.grid),
                format!("nx * ny <= {MAX_CELLS}"),
            ));
        }
        positive("dt", self.dt)?;
        int_in("max_steps", self.max_steps, 1, 10_000_000)?;
        finite_at_least("v_min", self.v_min, 0.0)?;
        positive("v_max", self.v_max)?;
        if self.v_min > self.v_max {
            return Err(CoreError::config(
                "v_min",
                self.v_min,
                format!("[0, v_max = {}]", self.v_max),
            ));
        }
        if !(self.phi_max.is_finite() && self.phi_max >= 0.0 && self.phi_max < 1.5) {
            return Err(CoreError::config("phi_max", self.phi_max, "[0, 1.5) rad"));
        }
        positive("wheelbase", self.wheelbase)?;
        positive("sensor_radius", self.sensor_radius)?;
        if let Some(radius) = self.neighbor_radius {
            finite_at_least("neighbor_radius", radius, 0.0)?;
        }
        finite_at_least("sigma", self.sigma, 0.0)?;
        finite_at_least("sigma_heading", self.sigma_heading, 0.0)?;
        finite_at_least("sigma_speed", self.sigma_speed, 0.0)?;
        finite_at_least("collision_distance", self.collision_distance, 0.0)?;
        positive("tau", self.tau)?;
        positive("tau_target", self.tau_target)?;
        if !(0.0..=1.0).contains(&self.detection_probability) {
            return Err(CoreError::config(
                "detection_probability",
                self.detection_probability,
                "[0, 1]",
            ));
        }
        for (name, weight) in [
            ("reward_uncertainty", self.reward_uncertainty),
            ("reward_target", self.reward_target),
            ("penalty_agent_collision", self.penalty_agent_collision),
            (
                "penalty_obstacle_collision",
                self.penalty_obstacle_collision,
            ),
        ] {
            if !weight.is_finite() {
                return Err(CoreError::config(name, weight, "a finite number"));
            }
        }
        for (k, obstacle) in self.obstacles.iter().enumerate() {
            obstacle
                .validate()
                .map_err(|why| CoreError::config(format!("obstacles[{k}]"), &why, "a circle with finite centre and radius > 0, or a convex polygon of >= 3 finite vertices (rect: min < max)"))?;
        }
        finite_at_least("spawn_spacing", self.spawn_spacing, 0.0)?;
        if self.spawn == SpawnMode::Explicit {
            if self.start_poses.len() != self.n_agents {
                return Err(CoreError::config(
                    "start_poses",
                    format!("{} poses", self.start_poses.len()),
                    format!(
                        "exactly n_agents = {} poses [x, y, theta] with spawn = \"explicit\"",
                        self.n_agents
                    ),
                ));
            }
            for (i, pose) in self.start_poses.iter().enumerate() {
                if !pose.iter().all(|v| v.is_finite()) {
                    return Err(CoreError::config(
                        format!("start_poses[{i}]"),
                        format!("{pose:?}"),
                        "finite numbers",
                    ));
                }
            }
        }
        int_in("scan_substeps", self.scan_substeps, 1, MAX_SUBSTEPS)?;
        int_in("obs_neighbors", self.obs_neighbors, 0, MAX_AGENTS)?;
        positive("pixels_per_meter", self.pixels_per_meter)?;
        let pixels = self.width * self.height * self.pixels_per_meter * self.pixels_per_meter;
        if pixels > MAX_IMAGE_PIXELS {
            return Err(CoreError::config(
                "pixels_per_meter",
                self.pixels_per_meter,
                format!(
                    "a value giving at most {MAX_IMAGE_PIXELS} pixels for a {} x {} m area",
                    self.width, self.height
                ),
            ));
        }
        Ok(())
    }
}

fn int_in(field: &str, value: usize, low: usize, high: usize) -> Result<()> {
    if value < low || value > high {
        return Err(CoreError::config(
            field,
            value,
            format!("an integer in [{low}, {high}]"),
        ));
    }
    Ok(())
}

fn positive(field: &str, value: f64) -> Result<()> {
    if !(value.is_finite() && value > 0.0) {
        return Err(CoreError::config(field, value, "a finite number > 0"));
    }
    Ok(())
}

fn finite_at_least(field: &str, value: f64, low: f64) -> Result<()> {
    if !(value.is_finite() && value >= low) {
        return Err(CoreError::config(
            field,
            value,
            format!("a finite number >= {low}"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_values() {
        let c = Config::default();
        assert_eq!((c.width, c.height), (150.0, 100.0));
        assert_eq!((c.n_agents, c.n_targets, c.sensor_radius), (6, 8, 20.0));
        assert_eq!(c.grid, [20, 10]);
        assert_eq!(c.perception_radius(), 20.0);
        c.validate().unwrap();
    }

    #[test]
    fn unknown_fields_are_rejected() {
        let err = Config::from_json(r#"{"n_agnets": 3}"#).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("n_agnets"), "{text}");
    }

    #[test]
    fn missing_fields_take_defaults() {
        let c = Config::from_json(r#"{"n_agents": 3}"#).unwrap();
        assert_eq!(c.n_agents, 3);
        assert_eq!(c.dt, 0.5);
    }

    #[test]
    fn invalid_values_name_field_and_range() {
        let err = Config::from_json(r#"{"dt": -1.0}"#).unwrap_err();
        assert_eq!(err, CoreError::config("dt", -1.0, "a finite number > 0"),);
        let err = Config::from_json(r#"{"v_min": 6.0}"#).unwrap_err();
        assert!(err.to_string().contains("v_min"));
        let err = Config::from_json(r#"{"map_sharing": "some"}"#).unwrap_err();
        assert!(err.to_string().contains("perceived"), "{err}");
        assert!(err.to_string().contains("`map_sharing`"), "{err}");
        let err = Config::from_json(r#"{"n_agents": -3}"#).unwrap_err();
        assert!(err.to_string().contains("`n_agents`"), "{err}");
        let err = Config::from_json(r#"{"obstacles": [{"type": "circle", "center": [1, 2]}]}"#)
            .unwrap_err();
        assert!(err.to_string().contains("obstacles[0]"), "{err}");
    }

    #[test]
    fn json_round_trip_is_exact() {
        let c = Config::preset("obstacles").unwrap();
        assert_eq!(Config::from_json(&c.to_json()).unwrap(), c);
    }

    #[test]
    fn presets_validate_and_unknown_preset_is_an_error() {
        for name in PRESET_NAMES {
            Config::preset(name).unwrap().validate().unwrap();
        }
        assert!(Config::preset("moon").is_err());
    }

    #[test]
    fn explicit_spawn_needs_one_pose_per_agent() {
        let err =
            Config::from_json(r#"{"spawn": "explicit", "n_agents": 2, "start_poses": [[1,1,0]]}"#)
                .unwrap_err();
        assert!(err.to_string().contains("start_poses"));
    }
}
