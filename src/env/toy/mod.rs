//! Pure-Rust tasks that need no MuJoCo: fast tests and teaching.

mod hardness;
mod pendulum;

pub use hardness::{HardnessMdp, HardnessValues, MAX_HARDNESS_DELAY, hardness_report};
pub use pendulum::Pendulum;
