//! The config's schema: for every field its name, type, default and the
//! values it accepts. `Config::validate` reads its ranges from [`allowed`],
//! so the schema and the validation cannot disagree; the Python package
//! (`coopsearch_env.config`) and the README's table read them from here.

use serde_json::{json, Map, Value};

use super::*;

/// The type of a field's JSON value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldType {
    /// A non-negative integer.
    Int,
    Float,
    /// A number or `null`.
    OptionalFloat,
    Bool,
    /// One of the names of [`Allowed::Choice`].
    Choice,
    /// Two integers.
    IntPair,
    /// This many numbers.
    FloatList(usize),
    /// A list of `[x, y, theta]`.
    Poses,
    /// A list of obstacle objects.
    Obstacles,
}

impl FieldType {
    pub fn name(self) -> &'static str {
        match self {
            FieldType::Int => "int",
            FieldType::Float => "float",
            FieldType::OptionalFloat => "float or null",
            FieldType::Bool => "bool",
            FieldType::Choice => "choice",
            FieldType::IntPair => "int pair",
            FieldType::FloatList(_) => "float list",
            FieldType::Poses => "poses",
            FieldType::Obstacles => "obstacles",
        }
    }
}

/// The values a field accepts, as `Config::validate` checks them.
#[derive(Debug, Clone, PartialEq)]
pub enum Allowed {
    /// An integer in `[low, high]` (for a pair: each of the two).
    Int {
        low: usize,
        high: usize,
    },
    /// A finite number in `[low, high]`; the ends are left out when open.
    Float {
        low: f64,
        high: f64,
        low_open: bool,
        high_open: bool,
    },
    /// One of these names.
    Choice(&'static [&'static str]),
    Bool,
    /// A rule on the whole value, in words.
    Rule(String),
}

impl Allowed {
    const fn closed(low: f64, high: f64) -> Allowed {
        Allowed::Float {
            low,
            high,
            low_open: false,
            high_open: false,
        }
    }

    /// `(0, high]`.
    const fn positive(high: f64) -> Allowed {
        Allowed::Float {
            low: 0.0,
            high,
            low_open: true,
            high_open: false,
        }
    }

    /// The allowed values as the core's error messages write them.
    pub fn text(&self) -> String {
        match self {
            Allowed::Int { low, high } => format!("an integer in [{low}, {high}]"),
            Allowed::Float {
                low,
                high,
                low_open,
                high_open,
            } => {
                let open = if *low_open { '(' } else { '[' };
                let close = if *high_open { ')' } else { ']' };
                format!("a finite number in {open}{low}, {high}{close}")
            }
            Allowed::Choice(names) => {
                let quoted: Vec<String> = names.iter().map(|n| format!("{n:?}")).collect();
                format!("one of {}", quoted.join(", "))
            }
            Allowed::Bool => "true or false".to_string(),
            Allowed::Rule(text) => text.clone(),
        }
    }

    /// Whether a finite or infinite number lies in a `Float` range.
    pub(super) fn holds(&self, value: f64) -> bool {
        match *self {
            Allowed::Float {
                low,
                high,
                low_open,
                high_open,
            } => {
                value.is_finite()
                    && if low_open { value > low } else { value >= low }
                    && if high_open {
                        value < high
                    } else {
                        value <= high
                    }
            }
            _ => false,
        }
    }

    fn to_value(&self) -> Value {
        match self {
            Allowed::Int { low, high } => json!({"int": [low, high]}),
            Allowed::Float {
                low,
                high,
                low_open,
                high_open,
            } => json!({"float": [low, high], "open": [low_open, high_open]}),
            Allowed::Choice(names) => json!({ "choice": names }),
            Allowed::Bool | Allowed::Rule(_) => json!({}),
        }
    }
}

/// The fields in declaration order (that of `Config`'s JSON), with their types.
pub const FIELDS: &[(&str, FieldType)] = &[
    ("n_agents", FieldType::Int),
    ("n_targets", FieldType::Int),
    ("width", FieldType::Float),
    ("height", FieldType::Float),
    ("grid", FieldType::IntPair),
    ("dt", FieldType::Float),
    ("max_steps", FieldType::Int),
    ("v_min", FieldType::Float),
    ("v_max", FieldType::Float),
    ("phi_max", FieldType::Float),
    ("wheelbase", FieldType::Float),
    ("sensor_radius", FieldType::Float),
    ("neighbor_radius", FieldType::OptionalFloat),
    ("sigma", FieldType::Float),
    ("sigma_heading", FieldType::Float),
    ("sigma_speed", FieldType::Float),
    ("collision_distance", FieldType::Float),
    ("tau", FieldType::Float),
    ("tau_target", FieldType::Float),
    ("detection_probability", FieldType::Float),
    ("map_sharing", FieldType::Choice),
    ("reward_mode", FieldType::Choice),
    ("reward_uncertainty", FieldType::Float),
    ("reward_target", FieldType::Float),
    ("penalty_agent_collision", FieldType::Float),
    ("penalty_obstacle_collision", FieldType::Float),
    ("obstacles", FieldType::Obstacles),
    ("clutter_count", FieldType::IntPair),
    ("clutter_size", FieldType::FloatList(2)),
    ("clutter_gap", FieldType::Float),
    ("clutter_shapes", FieldType::FloatList(3)),
    ("clutter_version", FieldType::Int),
    ("spawn", FieldType::Choice),
    ("spawn_spacing", FieldType::Float),
    ("start_poses", FieldType::Poses),
    ("scan_substeps", FieldType::Int),
    ("obs_neighbors", FieldType::Int),
    ("obs_rays", FieldType::Int),
    ("obs_ray_range", FieldType::Float),
    ("terminate_on_all_detected", FieldType::Bool),
    ("pixels_per_meter", FieldType::Float),
    ("planner_variant", FieldType::Choice),
    ("planner_nodes", FieldType::Int),
    ("planner_branches", FieldType::Int),
    ("planner_control_samples", FieldType::Int),
    ("planner_duration_steps", FieldType::IntPair),
    ("planner_cost", FieldType::Choice),
    ("planner_weight_frechet", FieldType::Float),
    ("planner_weight_hull", FieldType::Float),
    ("planner_weight_uncertainty", FieldType::Float),
    ("planner_weight_separation", FieldType::Float),
    ("planner_sampling", FieldType::Choice),
    ("replan_every", FieldType::Int),
    ("neighbor_guess", FieldType::Choice),
    ("guess_nodes", FieldType::Int),
    ("hotspot_clusters", FieldType::Int),
    ("hotspot_spread", FieldType::Float),
    ("hotspot_weight", FieldType::Float),
    ("obs_prior", FieldType::Bool),
    ("render_prior", FieldType::Bool),
    ("target_motion", FieldType::Choice),
    ("target_speed", FieldType::Float),
    ("target_turn", FieldType::Float),
    ("action_mode", FieldType::Choice),
    ("clip_actions", FieldType::Bool),
];

const WEIGHT: Allowed = Allowed::closed(-MAX_WEIGHT, MAX_WEIGHT);
const PLANNER_WEIGHT: Allowed = Allowed::closed(0.0, MAX_WEIGHT);

/// The values field `name` accepts (`None` for a name that is not a field).
/// A range that depends on other fields is given in words (`Rule`), or with
/// the further condition in [`also`].
pub fn allowed(name: &str) -> Option<Allowed> {
    use Allowed::{Bool, Choice, Int, Rule};
    Some(match name {
        "n_agents" => Int {
            low: 1,
            high: MAX_AGENTS,
        },
        "n_targets" => Int {
            low: 0,
            high: MAX_TARGETS,
        },
        "width" | "height" => Allowed::closed(AREA_SIDE.0, AREA_SIDE.1),
        "grid" => Int {
            low: 1,
            high: MAX_GRID_SIDE,
        },
        "dt" => Allowed::closed(DT.0, DT.1),
        "max_steps" => Int {
            low: 1,
            high: MAX_STEPS,
        },
        "v_min" => Rule("[-v_max, v_max]".to_string()),
        "v_max" => Allowed::positive(MAX_SPEED),
        "phi_max" => Allowed::Float {
            low: 0.0,
            high: MAX_STEERING,
            low_open: false,
            high_open: true,
        },
        "wheelbase" => Allowed::closed(WHEELBASE.0, WHEELBASE.1),
        "sensor_radius" => Allowed::positive(MAX_RADIUS),
        "neighbor_radius" => Allowed::closed(0.0, MAX_RADIUS),
        "sigma" => Allowed::closed(0.0, MAX_SIGMA),
        "sigma_heading" => Allowed::closed(0.0, MAX_SIGMA_HEADING),
        "sigma_speed" => Allowed::closed(0.0, MAX_SIGMA_SPEED),
        "collision_distance" | "spawn_spacing" | "clutter_gap" => {
            Allowed::closed(0.0, MAX_DISTANCE)
        }
        "tau" | "tau_target" => Allowed::closed(TAU.0, TAU.1),
        "detection_probability" | "hotspot_weight" => Allowed::closed(0.0, 1.0),
        "map_sharing" => Choice(&["none", "perceived", "global"]),
        "reward_mode" => Choice(&["individual", "team"]),
        "reward_uncertainty"
        | "reward_target"
        | "penalty_agent_collision"
        | "penalty_obstacle_collision" => WEIGHT,
        "obstacles" => Rule(format!(
            "at most {MAX_OBSTACLES} obstacles: circles with a radius > 0, rectangles with \
             min < max, convex polygons of 3 to {MAX_VERTICES} vertices; coordinates and radii \
             in [-{MAX_COORDINATE:e}, {MAX_COORDINATE:e}] m"
        )),
        "clutter_count" => Rule(format!(
            "[min, max] with min <= max <= {MAX_OBSTACLES} less the number of obstacles"
        )),
        "clutter_size" => Rule(format!(
            "[min, max] m with 0 < min <= max <= {MAX_DISTANCE}"
        )),
        "clutter_shapes" => Rule(format!(
            "[circles, rectangles, polygons] weights in [0, {MAX_WEIGHT:e}], not all 0"
        )),
        "clutter_version" => Rule(format!("one of {:?}", crate::layout::VERSIONS)),
        "spawn" => Choice(&["random", "edge", "explicit"]),
        "start_poses" => Rule(format!(
            "poses [x, y, theta] of finite numbers with |theta| <= {MAX_HEADING:e} rad, exactly \
             n_agents of them with spawn = \"explicit\""
        )),
        "scan_substeps" => Int {
            low: 1,
            high: MAX_SUBSTEPS,
        },
        "obs_neighbors" => Int {
            low: 0,
            high: MAX_AGENTS,
        },
        "obs_rays" => Int {
            low: 0,
            high: MAX_RAYS,
        },
        "obs_ray_range" | "hotspot_spread" => Allowed::positive(MAX_DISTANCE),
        "terminate_on_all_detected" | "obs_prior" | "render_prior" | "clip_actions" => Bool,
        "pixels_per_meter" => Allowed::positive(MAX_PIXELS_PER_METER),
        "planner_variant" => Choice(&["tuned", "paper"]),
        "planner_nodes" => Int {
            low: 1,
            high: MAX_PLANNER_NODES,
        },
        "planner_branches" => Int {
            low: 1,
            high: MAX_PLANNER_BRANCHES,
        },
        "planner_control_samples" => Int {
            low: 1,
            high: MAX_PLANNER_CONTROL_SAMPLES,
        },
        "planner_duration_steps" => Rule(format!(
            "[min, max] steps with 1 <= min <= max <= {MAX_PLANNER_DURATION_STEPS}"
        )),
        "planner_cost" => Choice(&["frechet", "hull", "uncertainty"]),
        "planner_weight_frechet"
        | "planner_weight_hull"
        | "planner_weight_uncertainty"
        | "planner_weight_separation" => PLANNER_WEIGHT,
        "planner_sampling" => Choice(&["importance", "uniform"]),
        "replan_every" => Int {
            low: 1,
            high: MAX_REPLAN_EVERY,
        },
        "neighbor_guess" => Choice(&["rrt", "constant_velocity"]),
        "guess_nodes" => Int {
            low: 0,
            high: MAX_GUESS_NODES,
        },
        "hotspot_clusters" => Int {
            low: 0,
            high: MAX_HOTSPOT_CLUSTERS,
        },
        "target_motion" => Choice(&["static", "random_walk", "waypoints"]),
        "target_speed" => Allowed::closed(0.0, MAX_SPEED),
        "target_turn" => Allowed::closed(0.0, std::f64::consts::PI),
        "action_mode" => Choice(&ActionMode::NAMES),
        _ => return None,
    })
}

/// A condition that `validate` checks besides [`allowed`], in words (one
/// that involves other fields).
pub fn also(name: &str) -> Option<String> {
    Some(match name {
        "grid" => format!("nx * ny <= {MAX_CELLS}"),
        "pixels_per_meter" => format!("at most {MAX_IMAGE_PIXELS} pixels for the area"),
        "clutter_gap" => "at least the turning diameter 2 wheelbase / tan(phi_max) with \
                          clutter_count above 0"
            .to_string(),
        "clutter_size" => "max + 2 clutter_gap at most the smaller side with clutter_count \
                           above 0"
            .to_string(),
        "planner_cost" => "\"frechet\" or \"hull\" with planner_variant = \"paper\"".to_string(),
        _ => return None,
    })
}

/// One field of the schema.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldSchema {
    pub name: &'static str,
    pub ty: FieldType,
    /// The default, as the config's JSON writes it.
    pub default: Value,
    pub allowed: Allowed,
    /// A further condition, in words.
    pub also: Option<String>,
}

impl FieldSchema {
    /// The allowed values in words: the range, then the further condition.
    pub fn text(&self) -> String {
        match &self.also {
            Some(more) => format!("{}; {more}", self.allowed.text()),
            None => self.allowed.text(),
        }
    }
}

/// Every field of `Config`, in declaration order.
pub fn schema() -> Vec<FieldSchema> {
    let defaults = match serde_json::to_value(Config::default()) {
        Ok(Value::Object(map)) => map,
        _ => Map::new(),
    };
    FIELDS
        .iter()
        .map(|&(name, ty)| FieldSchema {
            name,
            ty,
            default: defaults.get(name).cloned().unwrap_or(Value::Null),
            allowed: allowed(name).unwrap_or(Allowed::Rule(String::new())),
            also: also(name),
        })
        .collect()
}

/// The schema as a JSON list of objects: `name`, `type` (`"int"`,
/// `"float"`, `"float or null"`, `"bool"`, `"choice"`, `"int pair"`,
/// `"float list"`, `"poses"`, `"obstacles"`), `length` (for a float list),
/// `default`, `allowed` (the text the core's errors use), and one of `int`
/// (`[low, high]`, for a pair each of the two), `float` (`[low, high]` with
/// `open`: whether each end is left out) or `choice` (the names) when the
/// range is one of those.
pub fn schema_json() -> String {
    let fields: Vec<Value> = schema()
        .iter()
        .map(|field| {
            let mut entry = Map::new();
            entry.insert("name".into(), json!(field.name));
            entry.insert("type".into(), json!(field.ty.name()));
            if let FieldType::FloatList(n) = field.ty {
                entry.insert("length".into(), json!(n));
            }
            entry.insert("default".into(), field.default.clone());
            entry.insert("allowed".into(), json!(field.text()));
            if let Value::Object(range) = field.allowed.to_value() {
                entry.extend(range);
            }
            Value::Object(entry)
        })
        .collect();
    Value::Array(fields).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The config given by `json`, or the field named and the text shown.
    fn outcome(json: &str) -> std::result::Result<(), (String, String)> {
        match Config::from_json(json) {
            Ok(_) => Ok(()),
            Err(CoreError::InvalidConfig { field, allowed, .. }) => Err((field, allowed)),
            Err(other) => Err((String::new(), other.to_string())),
        }
    }

    /// `{"name": value}` with what that field's ends need of the others.
    fn with(name: &str, value: &str) -> String {
        match name {
            "grid" => format!(r#"{{"grid": [{value}, 1]}}"#),
            "pixels_per_meter" => format!(r#"{{"width": 1, "height": 1, "{name}": {value}}}"#),
            "width" | "height" => format!(r#"{{"pixels_per_meter": 1, "{name}": {value}}}"#),
            _ => format!(r#"{{"{name}": {value}}}"#),
        }
    }

    #[test]
    fn the_fields_are_the_configs_in_declaration_order() {
        let json = Config::default().to_json();
        let mut keys: Vec<(usize, &str)> = FIELDS
            .iter()
            .map(|&(name, _)| (json.find(&format!("\"{name}\":")).unwrap(), name))
            .collect();
        let map: Map<String, Value> = serde_json::from_str(&json).unwrap();
        assert_eq!(keys.len(), map.len(), "a field is missing from the schema");
        keys.sort();
        let order: Vec<&str> = keys.iter().map(|&(_, name)| name).collect();
        let names: Vec<&str> = FIELDS.iter().map(|&(name, _)| name).collect();
        assert_eq!(order, names);
        for field in schema() {
            assert!(allowed(field.name).is_some(), "{}", field.name);
            assert_eq!(field.default, map[field.name], "{}", field.name);
        }
        assert_eq!(allowed("no_such_field"), None);
    }

    /// Every integer and number range: the ends are accepted (closed ones),
    /// values beyond them are refused naming the field and the schema's text.
    #[test]
    fn validation_enforces_exactly_the_schemas_ranges() {
        let mut checked = 0;
        for field in schema() {
            let name = field.name;
            let refused = |value: String| {
                let (named, text) = outcome(&with(name, &value)).unwrap_err();
                assert!(named.starts_with(name), "{name} = {value}: {named}");
                assert_eq!(text, field.allowed.text(), "{name} = {value}");
            };
            match field.allowed {
                Allowed::Int { low, high } => {
                    for end in [low, high] {
                        assert_eq!(outcome(&with(name, &end.to_string())), Ok(()), "{name}");
                    }
                    if low > 0 {
                        refused((low - 1).to_string());
                    }
                    refused((high + 1).to_string());
                }
                Allowed::Float {
                    low,
                    high,
                    low_open,
                    high_open,
                } => {
                    let step = |x: f64| (x.abs() * 1e-9).max(1e-12);
                    for (end, open, outside) in [
                        (low, low_open, low - step(low)),
                        (high, high_open, high + step(high)),
                    ] {
                        let shown = format!("{end:?}");
                        if open {
                            refused(shown);
                        } else {
                            assert_eq!(outcome(&with(name, &shown)), Ok(()), "{name} = {end}");
                        }
                        refused(format!("{outside:?}"));
                    }
                }
                Allowed::Choice(names) => {
                    for choice in names {
                        let json = if (name, *choice) == ("spawn", "explicit") {
                            r#"{"n_agents": 1, "spawn": "explicit", "start_poses": [[5, 5, 0]]}"#
                                .to_string()
                        } else {
                            format!(r#"{{"{name}": "{choice}"}}"#)
                        };
                        assert_eq!(outcome(&json), Ok(()), "{name} = {choice}");
                    }
                    assert!(outcome(&format!(r#"{{"{name}": "no_such"}}"#)).is_err());
                }
                Allowed::Bool | Allowed::Rule(_) => continue,
            }
            checked += 1;
        }
        assert!(checked > 50, "{checked}");
    }

    #[test]
    fn the_json_lists_every_field_with_its_range() {
        let fields: Vec<Value> = serde_json::from_str(&schema_json()).unwrap();
        assert_eq!(fields.len(), FIELDS.len());
        let n_agents = &fields[0];
        assert_eq!(n_agents["name"], "n_agents");
        assert_eq!(n_agents["type"], "int");
        assert_eq!(n_agents["default"], 6);
        assert_eq!(n_agents["int"], json!([1, MAX_AGENTS]));
        assert_eq!(n_agents["allowed"], "an integer in [1, 256]");
        let sensor = fields
            .iter()
            .find(|f| f["name"] == "sensor_radius")
            .unwrap();
        assert_eq!(sensor["float"], json!([0.0, MAX_RADIUS]));
        assert_eq!(sensor["open"], json!([true, false]));
        let grid = fields.iter().find(|f| f["name"] == "grid").unwrap();
        assert_eq!(grid["allowed"], "an integer in [1, 4096]; nx * ny <= 65536");
        let shapes = fields
            .iter()
            .find(|f| f["name"] == "clutter_shapes")
            .unwrap();
        assert_eq!(shapes["length"], 3);
        assert_eq!(shapes["default"], json!([1.0, 1.0, 1.0]));
        let mode = fields.iter().find(|f| f["name"] == "action_mode").unwrap();
        assert_eq!(mode["choice"], json!(["hybrid", "control", "discrete"]));
    }
}
