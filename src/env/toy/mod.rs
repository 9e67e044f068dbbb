//! Pure-Rust tasks that need no MuJoCo: fast tests and teaching.

mod hardness;
mod pendulum;

pub use hardness::{HardnessMdp, HardnessValues};
pub use pendulum::Pendulum;
