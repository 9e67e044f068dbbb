//! Observation delay: delay distributions, the delayed-environment wrapper,
//! and the observability masks (velocity masking).

mod delayed;
mod mask;
mod sampler;
pub mod spec;

pub use delayed::{ActionHistory, DelayError, DelayedEnv, DelayedStep, Transition};
pub use mask::{MaskError, VelocityMask};
pub use sampler::DelaySampler;
pub use spec::{DelaySpec, DelaySpecError, MAX_DELAY, MaskMode, Observability};
