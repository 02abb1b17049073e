//! The agents' normalised actions (SPEC section 7) and their translation to
//! physical controls `(v, phi)` or "use the IDC planner". The one decoder of
//! every path: the ParallelEnv and the Gymnasium env (through
//! [`Simulator::step_normalised`](crate::sim::Simulator::step_normalised)),
//! the vector env ([`crate::vector::VectorSim`]), and the errors they raise.
//!
//! `"control"`: `a[0]` in `[-1, 1]` maps linearly to `[v_min, v_max]`, `a[1]` to
//! `[-phi_max, phi_max]`; `"hybrid"` adds `a[2] > 0`: follow the planner;
//! `"discrete"`: an index into [`CONTROL_PRIMITIVES`], or the planner after them.

pub use crate::config::ActionMode;
use crate::config::Config;
use crate::dynamics::Control;
use crate::error::{CoreError, Result};

/// What an agent does in a step: drive a control, or follow the IDC planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AgentAction {
    Control(Control),
    Planner,
}

/// One batch of normalised actions, one row per agent: `rows * width` real
/// numbers in the continuous modes, `rows` indices in discrete mode.
#[derive(Debug, Clone, Copy)]
pub enum Actions<'a> {
    Continuous(&'a [f64]),
    Discrete(&'a [i64]),
}

/// The discrete control primitives as `(speed / v_max, steering / phi_max)`:
/// stop, then two speeds times five steering angles (speeds clipped into
/// `[v_min, v_max]`).
pub const CONTROL_PRIMITIVES: [(f64, f64); 11] = [
    (0.0, 0.0),
    (0.5, -1.0),
    (0.5, -0.5),
    (0.5, 0.0),
    (0.5, 0.5),
    (0.5, 1.0),
    (1.0, -1.0),
    (1.0, -0.5),
    (1.0, 0.0),
    (1.0, 0.5),
    (1.0, 1.0),
];

/// The discrete action that means "use the IDC planner".
pub const PLANNER_ACTION: usize = CONTROL_PRIMITIVES.len();

/// Reads normalised actions for one config's control ranges.
#[derive(Debug, Clone)]
pub struct ActionDecoder {
    pub mode: ActionMode,
    /// Clip out-of-range (finite) continuous actions instead of rejecting
    /// them. A discrete index names a choice, so one out of range is refused
    /// whatever this says.
    pub clip: bool,
    lo: [f64; 2],
    hi: [f64; 2],
    scale: [f64; 2],
    offset: [f64; 2],
    primitives: [Control; CONTROL_PRIMITIVES.len()],
}

impl Default for ActionDecoder {
    /// The decoder of the default config.
    fn default() -> Self {
        ActionDecoder::of(&Config::default())
    }
}

impl ActionDecoder {
    /// The decoder of `config`'s `action_mode`, `clip_actions` and control ranges.
    pub fn of(config: &Config) -> Self {
        ActionDecoder::new(
            config.action_mode,
            config.clip_actions,
            config.v_min,
            config.v_max,
            config.phi_max,
        )
    }

    pub fn new(mode: ActionMode, clip: bool, v_min: f64, v_max: f64, phi_max: f64) -> Self {
        let primitives = CONTROL_PRIMITIVES.map(|(speed, steer)| Control {
            v: (speed * v_max).clamp(v_min, v_max),
            phi: (steer * phi_max).clamp(-phi_max, phi_max),
        });
        ActionDecoder {
            mode,
            clip,
            lo: [v_min, -phi_max],
            hi: [v_max, phi_max],
            // v = mid + a0 * half; phi = a1 * phi_max (+ 0, as the Python codec adds)
            scale: [(v_max - v_min) / 2.0, phi_max],
            offset: [(v_max + v_min) / 2.0, 0.0],
            primitives,
        }
    }

    /// Discrete actions: `0 ..= PLANNER_ACTION`.
    pub fn n_discrete(&self) -> usize {
        self.primitives.len() + 1
    }

    /// One agent's action space: `("box", width)` for `width` real numbers in
    /// `[-1, 1]`, or `("discrete", n)` for an index in `[0, n - 1]`, the last
    /// meaning "use the IDC planner".
    pub fn space_spec(&self) -> (&'static str, usize) {
        match self.mode {
            ActionMode::Discrete => ("discrete", self.n_discrete()),
            mode => ("box", mode.width()),
        }
    }

    /// What the allowed values of one agent's action are, for error messages
    /// (the Python adapters' conversion errors end with the same text).
    pub fn expected(&self) -> String {
        match self.mode {
            ActionMode::Control => {
                "expected 2 real numbers in [-1, 1] (a float32/float64 array of shape (2,))".into()
            }
            ActionMode::Hybrid => "expected 3 real numbers in [-1, 1] (a float32/float64 array \
                                   of shape (3,)): speed, steering, and > 0 to use the IDC planner"
                .into(),
            ActionMode::Discrete => format!(
                "expected an integer in [0, {}] (Python int or numpy integer; {PLANNER_ACTION} = \
                 use the IDC planner)",
                self.n_discrete() - 1
            ),
        }
    }

    /// Every row of `actions` decoded, `rows` of them, or the error of the
    /// first bad one: `bad(row, why)`, where `why` says what is wrong and what
    /// is allowed (`"is out of range: ...; expected ..."`). `lead` names and
    /// sizes the array's dimensions before the action's own (`[("n_agents",
    /// 6)]`), for the error of an array of the wrong size.
    pub fn decode_all(
        &self,
        actions: Actions<'_>,
        lead: &[(&str, usize)],
        bad: impl Fn(usize, String) -> CoreError,
    ) -> Result<Vec<AgentAction>> {
        let rows: usize = lead.iter().map(|&(_, size)| size).product();
        let width = self.mode.width();
        match (actions, self.mode) {
            (Actions::Discrete(values), ActionMode::Discrete) => {
                self.check_len(values.len(), rows, lead)?;
                values
                    .iter()
                    .enumerate()
                    .map(|(row, &a)| self.decode_discrete(a).map_err(|w| bad(row, w)))
                    .collect()
            }
            (Actions::Continuous(values), ActionMode::Control | ActionMode::Hybrid) => {
                self.check_len(values.len(), rows * width, lead)?;
                values
                    .chunks(width)
                    .enumerate()
                    .map(|(row, a)| self.decode_continuous(a).map_err(|w| bad(row, w)))
                    .collect()
            }
            (Actions::Discrete(_), _) => Err(CoreError::InvalidAction(format!(
                "integer actions given, but the action mode is continuous; {}",
                self.expected()
            ))),
            (Actions::Continuous(_), _) => Err(CoreError::InvalidAction(format!(
                "real-valued actions given, but the action mode is discrete; {}",
                self.expected()
            ))),
        }
    }

    fn check_len(&self, got: usize, want: usize, lead: &[(&str, usize)]) -> Result<()> {
        if got == want {
            return Ok(());
        }
        let mut names: Vec<String> = lead.iter().map(|(name, _)| name.to_string()).collect();
        let mut sizes: Vec<String> = lead.iter().map(|(_, size)| size.to_string()).collect();
        if self.mode != ActionMode::Discrete {
            names.push("width".into());
            sizes.push(self.mode.width().to_string());
        }
        Err(CoreError::InvalidAction(format!(
            "expected {want} action entries, shape ({}) = ({}), got {got}",
            names.join(", "),
            sizes.join(", ")
        )))
    }

    /// A continuous action (`mode.width()` numbers). The error says what is wrong
    /// and what is allowed, without naming the agent (the caller does).
    pub fn decode_continuous(&self, a: &[f64]) -> std::result::Result<AgentAction, String> {
        debug_assert_ne!(self.mode, ActionMode::Discrete);
        if a.len() != self.mode.width() {
            return Err(format!("has {} numbers; {}", a.len(), self.expected()));
        }
        if let Some(k) = a.iter().position(|x| !x.is_finite()) {
            return Err(format!(
                "is not finite: {a:?} (action[{k}] is {}); NaN and inf are never allowed; {}",
                a[k],
                self.expected()
            ));
        }
        if !self.clip {
            if let Some(k) = a.iter().position(|x| x.abs() > 1.0) {
                return Err(format!(
                    "is out of range: {a:?} (action[{k}] = {} is outside [-1, 1]); {} (or \
                     pass clip_actions=True to clip)",
                    a[k],
                    self.expected()
                ));
            }
        }
        if self.mode == ActionMode::Hybrid && a[2] > 0.0 {
            return Ok(AgentAction::Planner);
        }
        let scaled = |k: usize| {
            (a[k] * self.scale[k] + self.offset[k])
                .min(self.hi[k])
                .max(self.lo[k])
        };
        Ok(AgentAction::Control(Control {
            v: scaled(0),
            phi: scaled(1),
        }))
    }

    /// A discrete action: an index in range, in every mode (`clip_actions`
    /// is for continuous actions; clipping an index would pick a different
    /// action, such as the planner for any index past the end).
    pub fn decode_discrete(&self, index: i64) -> std::result::Result<AgentAction, String> {
        let top = self.n_discrete() as i64 - 1;
        if !(0..=top).contains(&index) {
            return Err(format!(
                "is out of range: {index}; {} (clip_actions does not apply to discrete actions)",
                self.expected()
            ));
        }
        let index = index as usize;
        Ok(if index == PLANNER_ACTION {
            AgentAction::Planner
        } else {
            AgentAction::Control(self.primitives[index])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decoder(mode: ActionMode, clip: bool) -> ActionDecoder {
        ActionDecoder::new(mode, clip, 0.0, 5.0, 0.6)
    }

    #[test]
    fn continuous_actions_map_linearly_onto_the_control_ranges() {
        let d = decoder(ActionMode::Control, false);
        let ctl = |a: &[f64]| match d.decode_continuous(a).unwrap() {
            AgentAction::Control(c) => (c.v, c.phi),
            AgentAction::Planner => panic!("control mode never plans"),
        };
        assert_eq!(ctl(&[-1.0, -1.0]), (0.0, -0.6));
        assert_eq!(ctl(&[1.0, 1.0]), (5.0, 0.6));
        assert_eq!(ctl(&[0.0, 0.5]), (2.5, 0.3));
    }

    #[test]
    fn hybrid_third_entry_above_zero_asks_for_the_planner() {
        let d = decoder(ActionMode::Hybrid, false);
        assert_eq!(
            d.decode_continuous(&[0.0, 0.0, 0.01]).unwrap(),
            AgentAction::Planner
        );
        assert!(matches!(
            d.decode_continuous(&[0.0, 0.0, 0.0]).unwrap(),
            AgentAction::Control(_)
        ));
    }

    #[test]
    fn bad_continuous_actions_are_refused_unless_clipping() {
        let d = decoder(ActionMode::Control, false);
        assert!(d
            .decode_continuous(&[f64::NAN, 0.0])
            .unwrap_err()
            .contains("not finite"));
        assert!(d
            .decode_continuous(&[1.5, 0.0])
            .unwrap_err()
            .contains("out of range"));
        assert!(d.decode_continuous(&[0.0]).is_err());
        let clipping = decoder(ActionMode::Control, true);
        assert_eq!(
            clipping.decode_continuous(&[-9.0e18, 3.0]).unwrap(),
            AgentAction::Control(Control { v: 0.0, phi: 0.6 })
        );
        assert!(clipping.decode_continuous(&[f64::INFINITY, 0.0]).is_err());
    }

    #[test]
    fn discrete_indices_pick_primitives_and_the_last_one_plans() {
        let d = decoder(ActionMode::Discrete, false);
        assert_eq!(d.n_discrete(), 12);
        assert_eq!(
            d.decode_discrete(0).unwrap(),
            AgentAction::Control(Control { v: 0.0, phi: 0.0 })
        );
        assert_eq!(
            d.decode_discrete(10).unwrap(),
            AgentAction::Control(Control { v: 5.0, phi: 0.6 })
        );
        assert_eq!(d.decode_discrete(11).unwrap(), AgentAction::Planner);
        assert!(d.decode_discrete(12).is_err());
        assert!(d.decode_discrete(i64::MIN).is_err());
    }

    #[test]
    fn clip_actions_never_clips_a_discrete_index() {
        let clipping = decoder(ActionMode::Discrete, true);
        assert_eq!(clipping.decode_discrete(11).unwrap(), AgentAction::Planner);
        for bad in [12, 1 << 40, -1, i64::MIN, i64::MAX] {
            let err = clipping.decode_discrete(bad).unwrap_err();
            assert!(err.contains("out of range"), "{err}");
            assert!(err.contains("does not apply"), "{err}");
        }
    }
}
