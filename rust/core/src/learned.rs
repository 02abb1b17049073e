//! Inference of exported actors (`coopsearch_env.learned`): the egocentric
//! features of an observation ([`features`]) and the network's forward pass
//! ([`mlp`]), one copy for the policy and for the trainer. A row's actions
//! depend on its observation and the weights alone, bit for bit, whatever the
//! batch, the threads and the machine.

pub mod features;
pub mod mlp;
pub mod synthetic;
mod tanh;

pub use features::{Egocentric, FeatureLayout};
pub use mlp::{Activation, Dense, Mlp, Normalisation};

use crate::error::{CoreError, Result};

/// An exported actor: observation (and, with a layout, its egocentric
/// features appended) -> network -> actions in `[-1, 1]`.
#[derive(Debug, Clone)]
pub struct Actor {
    mlp: Mlp,
    features: Option<Egocentric>,
}

impl Actor {
    /// The network, and the layout of the features it takes after the
    /// observation (`None`: the observation alone); its inputs must be the
    /// observation's entries and the features'.
    pub fn new(mlp: Mlp, layout: Option<FeatureLayout>) -> Result<Self> {
        if let Some(l) = &layout {
            if mlp.input_dim() != l.obs_dim() + l.extra_dim() {
                return Err(CoreError::Policy(format!(
                    "the network takes {} inputs, but the layout's observation ({}) and its \
                     egocentric features ({}) make {}",
                    mlp.input_dim(),
                    l.obs_dim(),
                    l.extra_dim(),
                    l.obs_dim() + l.extra_dim()
                )));
            }
        }
        Ok(Actor {
            mlp,
            features: layout.map(Egocentric::new),
        })
    }

    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    pub fn layout(&self) -> Option<&FeatureLayout> {
        self.features.as_ref().map(Egocentric::layout)
    }

    /// Entries of the observation the actor takes.
    pub fn obs_dim(&self) -> usize {
        self.layout()
            .map_or(self.mlp.input_dim(), FeatureLayout::obs_dim)
    }

    pub fn action_dim(&self) -> usize {
        self.mlp.output_dim()
    }

    /// Actions (`rows * action_dim`) of the rows of `obs` (`rows * obs_dim`, all finite).
    pub fn forward(&self, obs: &[f32], out: &mut [f32]) -> Result<()> {
        let width = self.obs_dim();
        let rows = features::check_rows(obs, width)?;
        self.mlp.run(rows, out, |row, dest| {
            let observation = &obs[row * width..(row + 1) * width];
            dest[..width].copy_from_slice(observation);
            if let Some(f) = &self.features {
                f.row(observation, &mut dest[width..]);
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_egocentric_actor_feeds_the_features_after_the_observation() {
        let layout = FeatureLayout::new(100.0, 50.0, 4, 2, 1, 1).unwrap();
        let (obs_dim, extra) = (layout.obs_dim(), layout.extra_dim());
        let inputs = obs_dim + extra;
        // a linear actor that reads one feature: the first wall distance
        let mut w = vec![0.0; inputs];
        w[obs_dim + 2 * features::BINS] = 1.0;
        let layer = Dense::new(0, &w, &[1, inputs], &[0.0], &[1], "identity").unwrap();
        let actor = Actor::new(Mlp::new(vec![layer.clone()], None).unwrap(), Some(layout)).unwrap();
        assert_eq!((actor.obs_dim(), actor.action_dim()), (obs_dim, 1));
        let mut obs = vec![0.0; obs_dim];
        obs[..4].copy_from_slice(&[0.9, 0.5, 1.0, 0.0]); // 10 m from the wall ahead
        let mut out = [0.0];
        actor.forward(&obs, &mut out).unwrap();
        assert!((out[0] - 10.0 / 50.0).abs() < 1e-6, "{out:?}");
        let other = FeatureLayout::new(100.0, 50.0, 4, 3, 1, 1).unwrap();
        let mlp = Mlp::new(vec![layer], None).unwrap();
        let message = Actor::new(mlp, Some(other)).unwrap_err().to_string();
        assert!(message.contains("the network takes"), "{message}");
    }
}
