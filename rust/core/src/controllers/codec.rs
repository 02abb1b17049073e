//! The scripted controllers' actions: a physical control to an action of the
//! env's action mode and back, with the env's own decoder
//! ([`ActionDecoder`]), so that a command's control is what the env drives.

use serde::{Deserialize, Serialize};

use crate::action::{ActionDecoder, ActionMode, CONTROL_PRIMITIVES};
use crate::config::Config;
use crate::dynamics::Control;
use crate::sim::AgentAction;

/// An action in the env's action space.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Action {
    /// `"control"` / `"hybrid"`: speed and steering in `[-1, 1]`, as float32
    /// (in `"hybrid"` mode the env's array adds `-1`: never the planner).
    Continuous([f32; 2]),
    /// `"discrete"`: an index of [`CONTROL_PRIMITIVES`] (never the planner).
    Discrete(usize),
}

/// What a controller decided for one agent: the action and the control it drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub action: Action,
    pub control: Control,
}

/// Physical controls to actions of one action mode and back, with the env's
/// own decoder, so that [`Command::control`] is what the env will drive.
#[derive(Debug, Clone)]
pub struct Codec {
    mode: ActionMode,
    decoder: ActionDecoder,
    v_min: f64,
    v_max: f64,
    phi_max: f64,
    /// The primitives' controls, as the env decodes them.
    primitives: Vec<Control>,
}

impl Codec {
    pub fn new(mode: ActionMode, config: &Config) -> Codec {
        let decoder = ActionDecoder::new(mode, true, config.v_min, config.v_max, config.phi_max);
        let primitives = (0..CONTROL_PRIMITIVES.len())
            .map(|k| match decoder.decode_discrete(k as i64) {
                Ok(AgentAction::Control(c)) => c,
                // Unreachable: every index below the planner's is a primitive.
                _ => Control::default(),
            })
            .collect();
        Codec {
            mode,
            decoder,
            v_min: config.v_min,
            v_max: config.v_max,
            phi_max: config.phi_max,
            primitives,
        }
    }

    pub fn mode(&self) -> ActionMode {
        self.mode
    }

    /// The primitives' controls, index by index.
    pub fn primitives(&self) -> &[Control] {
        &self.primitives
    }

    /// The control the env drives for `action`.
    pub fn decode(&self, action: Action) -> Control {
        let decoded = match action {
            Action::Continuous([speed, steer]) => self
                .decoder
                .decode_continuous(&[speed as f64, steer as f64, -1.0][..self.mode.width().max(2)]),
            Action::Discrete(k) => self.decoder.decode_discrete(k as i64),
        };
        match decoded {
            Ok(AgentAction::Control(c)) => c,
            // Unreachable for the actions encode makes (finite, in range, never
            // the planner); the slowest straight control is the harmless answer.
            _ => Control {
                v: self.v_min,
                phi: 0.0,
            },
        }
    }

    /// The action nearest `control` (in discrete mode the nearest primitive,
    /// in speed / `v_max` and steering / `phi_max`), with what it drives.
    pub fn encode(&self, control: Control) -> Command {
        let action = match self.mode {
            ActionMode::Discrete => Action::Discrete(self.nearest_primitive(control)),
            ActionMode::Control | ActionMode::Hybrid => {
                let half = (self.v_max - self.v_min) / 2.0;
                let speed = if half > 0.0 {
                    (control.v - (self.v_max + self.v_min) / 2.0) / half
                } else {
                    0.0
                };
                let steer = if self.phi_max > 0.0 {
                    control.phi / self.phi_max
                } else {
                    0.0
                };
                let unit = |a: f64| if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) } as f32;
                Action::Continuous([unit(speed), unit(steer)])
            }
        };
        self.command(action)
    }

    /// `action` with the control it drives.
    pub fn command(&self, action: Action) -> Command {
        Command {
            action,
            control: self.decode(action),
        }
    }

    /// The primitive nearest `control` (the first on ties).
    pub fn nearest_primitive(&self, control: Control) -> usize {
        let scale = (self.v_max.max(1e-9), self.phi_max.max(1e-9));
        let gap = |p: &Control| {
            let (dv, dp) = ((control.v - p.v) / scale.0, (control.phi - p.phi) / scale.1);
            dv * dv + dp * dp
        };
        let mut best = (f64::INFINITY, 0);
        for (k, p) in self.primitives.iter().enumerate() {
            let g = gap(p);
            if g < best.0 {
                best = (g, k);
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn encoded_actions_decode_to_what_the_env_drives() {
        let config = Config {
            v_min: 0.7,
            ..Config::default()
        };
        for mode in [
            ActionMode::Hybrid,
            ActionMode::Control,
            ActionMode::Discrete,
        ] {
            let codec = Codec::new(mode, &config);
            let decoder = ActionDecoder::new(mode, false, 0.7, 5.0, 0.6);
            for control in [
                Control { v: 5.0, phi: 0.6 },
                Control { v: 0.7, phi: -0.6 },
                Control { v: 3.3, phi: 0.1 },
                Control {
                    v: f64::NAN,
                    phi: 9.0,
                },
            ] {
                let command = codec.encode(control);
                let expected = match command.action {
                    Action::Continuous([a, b]) => {
                        let values = [a as f64, b as f64, -1.0];
                        decoder.decode_continuous(&values[..mode.width()])
                    }
                    Action::Discrete(k) => decoder.decode_discrete(k as i64),
                };
                assert_eq!(expected, Ok(AgentAction::Control(command.control)));
            }
        }
        let discrete = Codec::new(ActionMode::Discrete, &config);
        assert_eq!(
            discrete.encode(Control { v: 5.0, phi: 0.6 }).action,
            Action::Discrete(10)
        );
        assert_eq!(
            discrete.encode(Control { v: 0.0, phi: 0.0 }).action,
            Action::Discrete(0)
        );
    }
}
