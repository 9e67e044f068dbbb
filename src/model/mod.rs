//! The world model and its building blocks (DreamerV3, 2023, in burn).

pub mod activation;
pub mod baseline;
pub mod config;
pub mod conv;
pub mod dense;
pub mod device;
pub mod dist;
mod flex;
pub mod latent_ops;
pub mod nets;
pub mod norm;
pub mod optim;
pub mod patches;
pub mod policy_head;
pub mod preset;
pub mod returns;
pub mod rssm;
pub mod shared;
pub mod squared_error;
pub mod world_model;

pub use baseline::BaselineConfig;
pub use config::{FieldRange, FieldSpec, MODEL_FIELDS, ModelConfig};
pub use preset::Preset;
