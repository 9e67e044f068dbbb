//! An environment around another that states only what it changes
//! ([`Wrapper`]; every wrapper is an [`Env`]). The wrappers: `repeat.rs`
//! (action repeat), `mask.rs` (velocity masking) and `pixels.rs` (camera
//! pictures). A wrapper's file implements the trait by its path
//! (`super::wrappers::Wrapper`) rather than importing it, so that calls of
//! the `Env` methods there are not ambiguous.

use super::{Env, EnvError, EnvSpec, MjSim, PhysicsState, Segment, Step};

/// An environment around an inner one that changes part of what it does.
/// It names its inner environment and overrides what it changes; every
/// other method goes to the inner environment. Each `Wrapper` is an
/// [`Env`] (the methods are the same, with the same meaning).
pub trait Wrapper: Send {
    type Inner: Env + ?Sized;
    fn inner(&self) -> &Self::Inner;
    fn inner_mut(&mut self) -> &mut Self::Inner;

    fn spec(&self) -> &EnvSpec {
        self.inner().spec()
    }
    fn reset(&mut self, seed: Option<u64>) {
        self.inner_mut().reset(seed);
    }
    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        self.inner_mut().step(action)
    }
    fn observation(&self) -> &[f64] {
        self.inner().observation()
    }
    fn frame(&self) -> &[u8] {
        self.inner().frame()
    }
    fn elapsed_steps(&self) -> usize {
        self.inner().elapsed_steps()
    }
    fn physics_state(&self) -> Option<PhysicsState> {
        self.inner().physics_state()
    }
    fn set_physics_state(&mut self, state: &PhysicsState) -> Result<(), EnvError> {
        self.inner_mut().set_physics_state(state)
    }
    fn sim(&self) -> Option<&MjSim> {
        self.inner().sim()
    }
    fn sim_mut(&mut self) -> Option<&mut MjSim> {
        self.inner_mut().sim_mut()
    }
    fn sketch(&self) -> Vec<Segment> {
        self.inner().sketch()
    }
}

/// The `Inner`, `inner`, `inner_mut` and `spec` of a wrapper that keeps
/// its inner environment (of type `$inner`) in a field `inner` and its own
/// spec in a field `spec`.
macro_rules! inner_and_spec {
    ($inner:ty) => {
        type Inner = $inner;
        fn inner(&self) -> &$inner {
            &self.inner
        }
        fn inner_mut(&mut self) -> &mut $inner {
            &mut self.inner
        }
        fn spec(&self) -> &EnvSpec {
            &self.spec
        }
    };
}
pub(crate) use inner_and_spec;

impl<W: Wrapper> Env for W {
    fn spec(&self) -> &EnvSpec {
        Wrapper::spec(self)
    }
    fn reset(&mut self, seed: Option<u64>) {
        Wrapper::reset(self, seed);
    }
    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        Wrapper::step(self, action)
    }
    fn observation(&self) -> &[f64] {
        Wrapper::observation(self)
    }
    fn frame(&self) -> &[u8] {
        Wrapper::frame(self)
    }
    fn elapsed_steps(&self) -> usize {
        Wrapper::elapsed_steps(self)
    }
    fn physics_state(&self) -> Option<PhysicsState> {
        Wrapper::physics_state(self)
    }
    fn set_physics_state(&mut self, state: &PhysicsState) -> Result<(), EnvError> {
        Wrapper::set_physics_state(self, state)
    }
    fn sim(&self) -> Option<&MjSim> {
        Wrapper::sim(self)
    }
    fn sim_mut(&mut self) -> Option<&mut MjSim> {
        Wrapper::sim_mut(self)
    }
    fn sketch(&self) -> Vec<Segment> {
        Wrapper::sketch(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::make;

    /// A wrapper that changes nothing.
    struct Same(Box<dyn Env>);

    impl Wrapper for Same {
        type Inner = dyn Env;
        fn inner(&self) -> &(dyn Env + 'static) {
            &*self.0
        }
        fn inner_mut(&mut self) -> &mut (dyn Env + 'static) {
            &mut *self.0
        }
    }

    #[test]
    fn a_wrapper_that_changes_nothing_is_its_inner_environment() {
        let mut plain = make("dmc/cartpole-balance").unwrap();
        let mut same = Same(make("dmc/cartpole-balance").unwrap());
        Env::reset(&mut plain, Some(3));
        Env::reset(&mut same, Some(3));
        for k in 0..5 {
            let (a, b) = (
                Env::step(&mut plain, &[0.3]).unwrap(),
                Env::step(&mut same, &[0.3]).unwrap(),
            );
            assert_eq!(
                (a.reward, a.terminated, a.truncated),
                (b.reward, b.terminated, b.truncated),
                "step {k}"
            );
        }
        assert_eq!(Env::observation(&plain), Env::observation(&same));
        assert_eq!(Env::elapsed_steps(&same), 5);
        assert_eq!(Env::spec(&same).name, "dmc/cartpole-balance");
        let state = Env::physics_state(&same).expect("a MuJoCo task");
        assert_eq!(state.qpos, Env::physics_state(&plain).unwrap().qpos);
        Env::set_physics_state(&mut same, &state).unwrap();
        assert!(Env::sim(&same).is_some() && Env::sim_mut(&mut same).is_some());
        assert!(!Env::sketch(&same).is_empty());
        assert!(Env::frame(&same).is_empty());
    }
}
