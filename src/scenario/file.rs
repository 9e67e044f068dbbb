//! The scenario file as written: serde types, with the defaults that let a
//! minimal file be a few lines. Nothing here is checked beyond its type;
//! [`super::Scenario`] holds the checked, expanded form.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::acting::ActMode;
use crate::delay::{DelaySpec, Observability};
use crate::model::baseline::baseline_fields;
use crate::model::config::{FieldType, field_range, model_fields};
use crate::model::{BaselineConfig, ModelConfig};
use crate::strategy::Strategy;

/// The three kinds of scenario, written `Train(...)`, `Eval(...)` and
/// `Study(...)` (ron's `unwrap_variant_newtypes` extension lets the
/// variant's parentheses hold the struct's fields directly).
#[derive(Clone, Debug, Deserialize)]
pub enum ScenarioFile {
    Train(TrainFile),
    Eval(EvalFile),
    Study(StudyFile),
}

/// One training run.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainFile {
    #[serde(default)]
    pub name: Option<String>,
    pub task: String,
    #[serde(default = "default_strategy")]
    pub strategy: Strategy,
    #[serde(default = "no_delay")]
    pub delay: DelaySpec,
    #[serde(default = "full")]
    pub observability: Observability,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub obs: Obs,
    #[serde(default)]
    pub model: ModelSection,
    #[serde(default)]
    pub baseline: BaselineSection,
    #[serde(default)]
    pub train: TrainSection,
    #[serde(default)]
    pub eval: EvalSection,
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
}

/// Evaluations of trained checkpoints over a grid.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalFile {
    #[serde(default)]
    pub name: Option<String>,
    pub checkpoints: Vec<PathBuf>,
    /// `None`: each checkpoint's own strategy.
    #[serde(default)]
    pub strategies: Option<Vec<Strategy>>,
    pub delays: Vec<DelaySpec>,
    #[serde(default = "full_list")]
    pub observability: Vec<Observability>,
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    #[serde(default)]
    pub eval: EvalOnlySection,
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
}

/// A grid of training runs.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    #[serde(default)]
    pub name: Option<String>,
    pub tasks: Vec<String>,
    #[serde(default = "all_strategies")]
    pub strategies: Vec<Strategy>,
    pub delays: Vec<DelaySpec>,
    #[serde(default = "full_list")]
    pub observability: Vec<Observability>,
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    #[serde(default)]
    pub obs: Obs,
    #[serde(default)]
    pub model: ModelSection,
    #[serde(default)]
    pub baseline: BaselineSection,
    #[serde(default)]
    pub train: TrainSection,
    #[serde(default)]
    pub eval: EvalSection,
    #[serde(default)]
    pub out_dir: Option<PathBuf>,
}

/// What the agent observes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Obs {
    /// The task's observation vector.
    #[default]
    Proprio,
    /// Rendered RGB images, `size` x `size` (dmc/ tasks only).
    Pixels {
        #[serde(default = "default_pixels")]
        size: u32,
        /// Fast (the default: shadows and multisampling off) or Full
        /// (dm_control's default rendering, as the paper's agents saw).
        #[serde(default)]
        quality: crate::env::RenderQuality,
    },
}

impl Obs {
    /// The picture's size, for pixel observations.
    pub fn frame(&self) -> Option<crate::env::FrameShape> {
        match *self {
            Obs::Proprio => None,
            Obs::Pixels { size, quality } => Some(crate::env::FrameShape::square(size as usize).with_quality(quality)),
        }
    }
}

/// Declares a scenario section over a configuration's field list: `$section`
/// holds a preset's name (default `$preset`) and one optional override per
/// field of `$config`, whose messages name the field `$prefix.field`.
macro_rules! declare_section {
    ($section:ident, $config:ident, $prefix:literal, $preset:literal, $what:literal; $( $(#[doc = $doc:literal])* $name:ident : $ty:ty, $kind:ident $range:tt $(, unset $unset:literal)?; )*) => {
        #[doc = $what]
        #[derive(Clone, Debug, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct $section {
            pub preset: String,
            $( pub $name: Option<<$ty as FieldType>::Value>, )*
        }

        impl Default for $section {
            fn default() -> Self {
                Self {
                    preset: $preset.into(),
                    $( $name: None, )*
                }
            }
        }

        impl $section {
            /// Sets every field given to `config`, each checked against its
            /// range; returns the fields out of range with their messages
            /// (those stay as the preset has them).
            pub fn apply(&self, config: &mut $config) -> Vec<(&'static str, String)> {
                let mut wrong = Vec::new();
                $(
                    if let Some(value) = self.$name {
                        let range = field_range!($kind $range);
                        let name = concat!($prefix, ".", stringify!($name));
                        match range.check(name, <$ty as FieldType>::number(value), &value) {
                            Ok(()) => FieldType::set(&mut config.$name, value),
                            Err(message) => wrong.push((stringify!($name), message)),
                        }
                    }
                )*
                wrong
            }
        }
    };
}

model_fields!(declare_section ModelSection, ModelConfig, "model", "small", "The agent: a preset, optionally with some of its sizes and hyperparameters replaced (any field of [`ModelConfig`]; the fields are declared once, in `model::config`).");

baseline_fields!(declare_section BaselineSection, BaselineConfig, "baseline", "sac", "The model-free baselines' hyperparameters (Sac, SacAugmented, DcAc): a preset with some fields replaced (the fields are declared once, in `model::baseline`).");

/// The training budget and cadence. Steps are agent steps: one action of
/// the agent, which is `action_repeat` control steps (frames) of the task.
#[derive(Clone, Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSection {
    pub env_steps: u64,
    pub train_ratio: f64,
    pub envs: usize,
    pub batch: usize,
    pub seq_len: usize,
    pub prefill: u64,
    /// `None`: 2 for dmc/ tasks, 1 otherwise.
    pub action_repeat: Option<usize>,
    pub checkpoint_every: u64,
    /// `None`: the largest delay of the run.
    pub max_delay: Option<usize>,
}

impl Default for TrainSection {
    fn default() -> Self {
        Self {
            env_steps: 500_000,
            train_ratio: 512.0,
            envs: 4,
            batch: 16,
            seq_len: 64,
            prefill: 2_500,
            action_repeat: None,
            checkpoint_every: 50_000,
            max_delay: None,
        }
    }
}

/// Evaluation during training.
#[derive(Clone, Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalSection {
    pub episodes: usize,
    /// Agent steps between evaluations; 0: only at the end.
    pub every: u64,
    pub mode: ActMode,
}

impl Default for EvalSection {
    fn default() -> Self {
        Self {
            episodes: 10,
            every: 10_000,
            mode: ActMode::Sample,
        }
    }
}

/// Evaluation of a checkpoint (no training, so no cadence).
#[derive(Clone, Debug, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalOnlySection {
    pub episodes: usize,
    pub mode: ActMode,
}

impl Default for EvalOnlySection {
    fn default() -> Self {
        let EvalSection { episodes, mode, .. } = EvalSection::default();
        Self { episodes, mode }
    }
}

pub const DEFAULT_OUT_DIR: &str = "runs";

fn default_strategy() -> Strategy {
    Strategy::Extended
}

fn no_delay() -> DelaySpec {
    DelaySpec::Constant(0)
}

fn full() -> Observability {
    Observability::Full
}

fn full_list() -> Vec<Observability> {
    vec![Observability::Full]
}

fn default_seeds() -> Vec<u64> {
    vec![0]
}

fn all_strategies() -> Vec<Strategy> {
    Strategy::WORLD_MODEL.to_vec()
}

fn default_pixels() -> u32 {
    64
}
