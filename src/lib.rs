//! delaylab: reinforcement learning from delayed observations with world
//! models.
//!
//! The library holds everything; the `delaylab` binary is a thin command
//! line over it.

pub mod bench;
pub mod delay;
pub mod env;
pub mod input;
pub mod model;
pub mod replay;
pub mod scenario;
pub mod strategy;
