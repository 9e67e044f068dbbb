//! DreamerV3's learning core against the reference implementation's own
//! numbers (indylab/DelayedDreamer, the paper's JAX fork): golden values in
//! `tests/golden/dreamer/`, written by `scripts/golden/dreamer/generate.sh`
//! from a checkout of the reference.
//!
//! - `functions`: symlog and symexp, the two-hot heads, the return
//!   normaliser, the latents' unimix, the KL losses with free bits and the
//!   lambda returns, each on its own inputs (`functions.json`).
//! - `networks`: one small configuration with the reference's initial
//!   weights loaded (`weights`): encoder, decoder and heads, the RSSM's
//!   posterior and prior over sequences with resets, the world-model loss
//!   terms (`update.json`).
//! - `updates`: on the same configuration and the reference's own random
//!   draws, imagination (undelayed, Extended at d = 3, Latent at d = 3),
//!   the actor and critic losses, return normalisation, gradient norms, and
//!   the parameters after one and after three full updates.
//!
//! Tolerances are given where each comparison is made, with the reason.
//! Both sides compute in f32; sums in another order and other kernels
//! (XLA's against burn's) differ by a few ulp per operation.

mod functions;
mod golden;
mod networks;
mod updates;
mod weights;
