//! Named presets of the agent's sizes and hyperparameters (each field is
//! declared in `config.rs`); a scenario file overrides any field.

use serde::{Deserialize, Serialize};

use super::config::ModelConfig;

impl Default for ModelConfig {
    fn default() -> Self {
        Preset::Small.config()
    }
}

/// Named starting points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// For CPUs: deter 64, units 64, 8 x 8 latents, a 2 x 64 encoder,
    /// imagination from 128 starts, learning rates 3e-4 (model) and 1e-4
    /// (actor and critic); it learns the pendulum in a few minutes and
    /// cartpole-balance in tens of minutes on 2 cores.
    Tiny,
    /// The paper's model (deter 512, units 512, 2 layers; encoder 5 x 1024).
    Small,
    Medium,
    Large,
}

impl Preset {
    pub const ALL: [Preset; 4] = [Preset::Tiny, Preset::Small, Preset::Medium, Preset::Large];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Tiny => "tiny",
            Preset::Small => "small",
            Preset::Medium => "medium",
            Preset::Large => "large",
        }
    }

    pub fn config(self) -> ModelConfig {
        let (deter, units, layers, cnn_depth, encoder_units, encoder_layers, stoch) = match self {
            Preset::Tiny => (64, 64, 2, 16, 64, 2, 8),
            Preset::Small => (512, 512, 2, 32, 1024, 5, 32),
            Preset::Medium => (1024, 640, 3, 48, 1024, 5, 32),
            Preset::Large => (2048, 768, 4, 64, 1024, 5, 32),
        };
        let cpu = self == Preset::Tiny;
        ModelConfig {
            deter,
            units,
            layers,
            stoch,
            classes: stoch,
            encoder_units,
            encoder_layers,
            cnn_depth,
            unimix: 0.01,
            bins: 255,
            free_bits: 1.0,
            kl_dynamics_scale: 0.5,
            kl_representation_scale: 0.1,
            horizon: 15,
            // A CPU can afford few updates: tiny imagines from 128 of the
            // 1024 replayed states and steps 3x larger (docs/performance.md,
            // the learning benchmark).
            imagination_starts: cpu.then_some(128),
            gamma: 1.0 - 1.0 / 333.0,
            lambda: 0.95,
            actor_entropy: 3e-4,
            return_ema_decay: 0.99,
            slow_critic_mix: 0.02,
            model_lr: if cpu { 3e-4 } else { 1e-4 },
            model_eps: 1e-8,
            model_clip: 1000.0,
            actor_critic_lr: if cpu { 1e-4 } else { 3e-5 },
            critic_lr: None,
            actor_critic_eps: 1e-5,
            actor_critic_clip: 100.0,
        }
    }
}

impl ModelConfig {
    /// The critic's learning rate: `critic_lr`, else the actor's.
    pub fn critic_lr(&self) -> f64 {
        self.critic_lr.unwrap_or(self.actor_critic_lr)
    }

    /// Every width set to `width`: the GRU state, the hidden layers and the
    /// vector encoder and decoder (the reference's "128" model is the small
    /// preset at width 128: 32 x 32 latents, a 5 x 128 encoder).
    pub fn with_width(self, width: usize) -> Self {
        ModelConfig {
            deter: width,
            units: width,
            encoder_units: width,
            ..self
        }
    }

    /// A model small enough for unit tests to build and train in
    /// milliseconds (the tiny preset's hyperparameters, smaller sizes).
    #[cfg(test)]
    pub(crate) fn for_tests() -> Self {
        ModelConfig {
            deter: 32,
            units: 32,
            layers: 1,
            stoch: 4,
            classes: 4,
            encoder_units: 16,
            encoder_layers: 1,
            ..Preset::Tiny.config()
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown preset `{s}`; expected tiny, small, medium or large"))
    }
}
