//! Observation delay: delay distributions, the delayed-environment wrapper,
//! and the stack of wrappers an agent acts through ([`agent_env`]).

mod delayed;
mod sampler;
pub mod spec;

pub use delayed::{ActionHistory, DelayError, DelayedEnv, DelayedStep, Transition};
pub use sampler::DelaySampler;
pub use spec::{DelaySpec, DelaySpecError, MAX_DELAY, Observability, modern_label};

use crate::env::{MaskError, VelocityMask};

/// Why an agent's environment could not be made.
#[derive(Debug, thiserror::Error)]
pub enum StackError {
    #[error(transparent)]
    Env(#[from] crate::env::EnvError),
    #[error(transparent)]
    Mask(#[from] MaskError),
    #[error(transparent)]
    Delay(#[from] DelayError),
    #[error(transparent)]
    DelaySpec(#[from] DelaySpecError),
}

/// The environments an agent acts in: a task behind its wrappers, delayed.
pub type AgentEnv = DelayedEnv<Box<dyn crate::env::Env>>;

/// The environment an agent acts in, built in the one order every command
/// uses: the task (with `params`), action repeat, the observability mask,
/// the camera when `frame` asks for pictures, then the delay (`max_delay` bounds what [`DelayedEnv::set_delay`] may
/// set later).
pub fn agent_env(
    task: &str,
    params: crate::env::TaskParams,
    action_repeat: usize,
    observability: &Observability,
    frame: Option<crate::env::FrameShape>,
    delay: &DelaySpec,
    max_delay: usize,
) -> Result<AgentEnv, StackError> {
    use crate::env::{ActionRepeat, Env};
    let env = crate::env::make_with(task, params)?;
    let env: Box<dyn Env> = if action_repeat > 1 {
        Box::new(ActionRepeat::new(env, action_repeat)?)
    } else {
        env
    };
    let env: Box<dyn Env> = match *observability {
        Observability::Full => env,
        Observability::VelocityMask { rho, mode, seed } => Box::new(VelocityMask::new(env, rho, mode, seed)?),
    };
    // dm_control's pixel tasks look through camera 0 (only its quadrupeds,
    // which delaylab lacks, use another).
    let env: Box<dyn Env> = match frame {
        None => env,
        Some(frame) => Box::new(crate::env::PixelObs::new(env, 0, frame)?),
    };
    let sampler = DelaySampler::new(delay)?;
    let max_delay = max_delay.max(sampler.max());
    Ok(DelayedEnv::new(env, sampler, max_delay)?)
}
