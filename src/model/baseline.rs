//! The model-free baselines' sizes and hyperparameters (SAC and the delay
//! methods built on it, `crate::learner::sac`), each field declared once as
//! the world model's are (`model::config`): the configuration
//! ([`BaselineConfig`]), its table ([`BASELINE_FIELDS`]) and the scenario's
//! `baseline:` section follow from the list. The batch, the train ratio
//! and the random steps before learning are the run's `train:` settings.

use crate::model::config::declare_config;

/// Calls `$then!` with every field of the baselines' configuration, in the
/// form of `model_fields!`.
macro_rules! baseline_fields {
    ($then:ident $($args:tt)*) => {
        $then! {
            $($args)*;
            /// Width of the hidden layers of the actor and of each critic.
            units: usize, Count(1, 16_384);
            /// Hidden layers (ReLU) of the actor and of each critic.
            layers: usize, Count(1, 16);
            /// The actor's learning rate (Adam).
            actor_lr: f64, Real(0.0, 1.0, open);
            /// The critics' learning rate (Adam).
            critic_lr: f64, Real(0.0, 1.0, open);
            /// The entropy temperature's learning rate (Adam, on log alpha).
            alpha_lr: f64, Real(0.0, 1.0, open);
            /// Discount.
            gamma: f64, Real(0.0, 1.0, open);
            /// How far the target critics move towards the critics per update
            /// (Polyak averaging).
            tau: f64, Real(0.0, 1.0, open);
            /// The entropy temperature alpha before the first update.
            initial_alpha: f64, Real(0.0, 1e6, open);
            /// A fixed entropy temperature alpha instead of a tuned one.
            fixed_alpha: Option<f64>, Real(0.0, 1e6, closed), unset "tuned towards target_entropy";
            /// The entropy the temperature is tuned towards, in nats.
            target_entropy: Option<f64>, Real(-1e6, 1e6, closed), unset "minus the number of action components";
            /// The most transitions the replay keeps (the run's budget when smaller).
            replay_capacity: usize, Count(1, 1 << 26);
            /// Transitions per update (DC/AC: segments), in place of the train
            /// section's `batch`, which a study shares with its world-model
            /// strategies, whose batch counts sequences.
            batch: Option<usize>, Count(1, 1 << 20), unset "the train section's batch";
            /// Transitions replayed per agent step, in place of the train
            /// section's `train_ratio`.
            train_ratio: Option<f64>, Real(0.0, 1e5, open), unset "the train section's train_ratio";
        }
    };
}
pub(crate) use baseline_fields;

baseline_fields!(declare_config BaselineConfig, BASELINE_FIELDS, "Sizes and hyperparameters of the model-free baselines (SAC, Haarnoja et al. 2018).");

/// The baselines' presets.
pub const BASELINE_PRESETS: [&str; 2] = ["sac", "dcac"];

impl BaselineConfig {
    /// The preset `name`: "sac" is the appendix of Haarnoja et al. (2018,
    /// "Soft Actor-Critic Algorithms and Applications", table 1): Adam at
    /// 3e-4 for all three, 2 x 256 ReLU layers, discount 0.99, Polyak 0.005,
    /// a replay of a million transitions, the entropy target -dim(A); the
    /// initial temperature 1 (their code's, and Stable-Baselines3's).
    /// "dcac" is the same with the temperature fixed at 0.2: the default
    /// configuration of Bouteiller et al.'s code (rmst/rlrd, reward scale 5
    /// with entropy scale 1), whose batch is 128 (`baseline.batch`, or
    /// `train.batch` in a file of baselines only).
    pub fn preset(name: &str) -> Option<BaselineConfig> {
        match name {
            "sac" => Some(BaselineConfig {
                units: 256,
                layers: 2,
                actor_lr: 3e-4,
                critic_lr: 3e-4,
                alpha_lr: 3e-4,
                gamma: 0.99,
                tau: 0.005,
                initial_alpha: 1.0,
                fixed_alpha: None,
                target_entropy: None,
                replay_capacity: 1_000_000,
                batch: None,
                train_ratio: None,
            }),
            "dcac" => Some(BaselineConfig {
                fixed_alpha: Some(0.2),
                ..BaselineConfig::preset("sac")?
            }),
            _ => None,
        }
    }

    /// The entropy target for `action_dim` action components.
    pub fn target_entropy(&self, action_dim: usize) -> f64 {
        self.target_entropy.unwrap_or(-(action_dim as f64))
    }
}

impl Default for BaselineConfig {
    fn default() -> Self {
        BaselineConfig::preset("sac").expect("the sac preset exists")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_lies_in_the_ranges_and_documents_its_fields() {
        for name in BASELINE_PRESETS {
            let config = BaselineConfig::preset(name).unwrap();
            for field in BASELINE_FIELDS {
                assert!(!field.doc.trim().is_empty(), "{} has no doc", field.name);
                match config.field_text(field.name) {
                    Some(text) => {
                        let value: f64 = text.parse().unwrap();
                        assert!(
                            field.range.check(field.name, value, &text).is_ok(),
                            "{name}: {}",
                            field.name
                        );
                    }
                    None => assert!(field.optional && field.unset.is_some(), "{name}: {}", field.name),
                }
            }
        }
        assert_eq!(BaselineConfig::preset("sack"), None);
        assert_eq!(BaselineConfig::default().target_entropy(3), -3.0);
    }
}
