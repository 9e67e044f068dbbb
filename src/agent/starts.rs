//! Where the imagination of a training update starts, as the strategy says
//! ([`Strategy::imagination_start`](crate::strategy::Strategy::imagination_start)),
//! from the posteriors of a replayed batch.

use burn::module::Module;
use burn::tensor::{Int, Tensor, TensorData};
use rand::seq::index;

use super::Agent;
use super::imagine::Imagination;
use crate::model::rssm::LatentState;
use crate::model::world_model::{SequenceBatch, WorldModel};
use crate::replay::Batch;
use crate::strategy::ImaginationStart;

impl Agent {
    /// The imagination of an update and 1 - is_terminal of each start. The
    /// starts are the posteriors of the batch (time-major, detached), all
    /// or `imagination_starts` of them at random, then:
    /// - [`ImaginationStart::Posterior`]: as they are.
    /// - [`ImaginationStart::RolledPrior`]: each rolled forward through the
    ///   prior with the actions executed while its observation was under
    ///   way (as many as its own delay).
    /// - [`ImaginationStart::Ahead`]: with the first `train_delay` executed
    ///   actions as the pending ones.
    ///
    /// `world_model` is the one imagination runs with (the stepped one);
    /// `roll_draws` the latents' draws of the roll to the present, one
    /// [N, stoch] per step (drawn when `None`). 1 - is_terminal is the
    /// start's continue, except for a start rolled to the present: there,
    /// as in the reference, the continue head's mode on the rolled state.
    pub fn imagination(
        &mut self,
        world_model: &WorldModel,
        posts: &[LatentState],
        data: &SequenceBatch,
        batch: &Batch,
        roll_draws: Option<Vec<Tensor<2>>>,
    ) -> (Imagination, Tensor<1>) {
        let cat = |part: fn(&LatentState) -> Tensor<2>| Tensor::cat(posts.iter().map(part).collect(), 0);
        let cat3 = Tensor::cat(posts.iter().map(|p| p.probs.clone()).collect(), 0);
        let mut start = LatentState {
            deter: cat(|p| p.deter.clone()),
            stoch: cat(|p| p.stoch.clone()),
            probs: cat3,
        }
        .detach();
        let [b, t] = data.is_terminal.dims();
        let n = b * t;
        // Time-major, as the states: row s * B + i is step s of sequence i.
        fn time_major<T: Copy>(values: &[T], width: usize, b: usize, t: usize) -> Vec<T> {
            let mut out = Vec::with_capacity(values.len());
            for step in 0..t {
                for seq in 0..b {
                    let at = (seq * t + step) * width;
                    out.extend_from_slice(&values[at..at + width]);
                }
            }
            out
        }
        let device = self.device.clone();
        let tensor = |values: Vec<f32>, width: usize| -> Tensor<2> {
            let rows = values.len() / width.max(1);
            Tensor::from_data(TensorData::new(values, [rows, width]), &device)
        };
        let mut continues = data
            .is_terminal
            .clone()
            .swap_dims(0, 1)
            .reshape([n])
            .neg()
            .add_scalar(1.0)
            .detach();
        let action_dim = self.shape.action_dim;
        let how = self.shape.strategy.imagination_start();
        let uses_actions = how != ImaginationStart::Posterior && batch.max_delay > 0;
        let next_width = batch.max_delay * action_dim;
        let mut pending = uses_actions.then(|| tensor(time_major(&batch.action_next, next_width, b, t), next_width));
        // Each start's own delay (the actions executed while it was under
        // way), for a roll to the present.
        let mut delays = (how == ImaginationStart::RolledPrior).then(|| time_major(&batch.delay, 1, b, t));
        if let Some(k) = self.config.imagination_starts.filter(|&k| k < n) {
            let picked: Vec<usize> = index::sample(&mut self.rng, n, k).into_iter().collect();
            let ids: Vec<i64> = picked.iter().map(|&i| i as i64).collect();
            let rows = Tensor::<1, Int>::from_data(TensorData::new(ids, [k]), &self.device);
            start = LatentState {
                deter: start.deter.select(0, rows.clone()),
                stoch: start.stoch.select(0, rows.clone()),
                probs: start.probs.select(0, rows.clone()),
            };
            continues = continues.select(0, rows.clone());
            pending = pending.map(|p| p.select(0, rows));
            delays = delays.map(|d| picked.iter().map(|&i| d[i]).collect());
        }
        let split = |pending: Tensor<2>, d: usize| -> Vec<Tensor<2>> {
            let rows = pending.dims()[0];
            (0..d)
                .map(|i| pending.clone().slice([0..rows, i * action_dim..(i + 1) * action_dim]))
                .collect()
        };
        let actor_input = self.shape.actor_input();
        let imagination = match (how, pending, delays) {
            (ImaginationStart::RolledPrior, Some(pending), Some(delays)) => {
                let delays: Vec<usize> = delays.iter().map(|&d| d as usize).collect();
                let world_model = world_model.clone().no_grad();
                let longest = delays.iter().copied().max().unwrap_or(0);
                let actions = split(pending, longest);
                let rolled = match roll_draws {
                    Some(draws) => {
                        world_model
                            .rssm
                            .roll_prior_with(start, &delays, |r| actions[r].clone(), |r| draws[r].clone())
                    }
                    None => world_model.rssm.roll_prior(start, &delays, |r| actions[r].clone()),
                }
                .detach();
                continues = world_model
                    .predict_continue(rolled.features())
                    .greater_elem(0.5)
                    .float()
                    .detach();
                Imagination::from_states(rolled, actor_input)
            }
            (ImaginationStart::Ahead, Some(pending), _) => Imagination {
                start,
                pending: split(pending, self.train_delay.min(batch.max_delay)),
                actor_input,
            },
            _ => Imagination::from_states(start, actor_input),
        };
        (imagination, continues)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::tests::{replay_with_episode, shape};
    use crate::model::ModelConfig;
    use crate::strategy::Strategy;
    use burn::tensor::Device;

    #[test]
    fn latent_starts_are_the_posteriors_rolled_through_the_executed_actions() {
        let device = Device::flex().autodiff();
        let config = ModelConfig::for_tests();
        let mut agent = Agent::new(config, shape(Strategy::Latent, 1), 1, 1, &device);
        let mut replay = replay_with_episode(3, 2, 20, 1);
        let batch = replay.sample(2, 5).unwrap();
        let data = agent.sequence_batch(&batch);
        let (_, posts) = agent.nets.world_model.loss(&data);
        let world_model = agent.nets.world_model.clone();
        let (imagination, _) = agent.imagination(&world_model, &posts, &data, &batch, None);
        assert!(imagination.pending.is_empty(), "Latent imagines from rolled states");
        let start = imagination.start;
        // Row s * B + i is step s of sequence i; one prior step with a_k.
        let (b, t) = (2, 5);
        for (step, post) in posts.iter().enumerate().take(t) {
            for seq in 0..b {
                let row = step * b + seq;
                let one = |x: &Tensor<2>| x.clone().slice([seq..seq + 1, 0..x.dims()[1]]);
                let previous = LatentState {
                    deter: one(&post.deter),
                    stoch: one(&post.stoch),
                    probs: post
                        .probs
                        .clone()
                        .slice([seq..seq + 1, 0..post.probs.dims()[1], 0..post.probs.dims()[2]]),
                };
                let action = Tensor::<2>::from_data(
                    TensorData::new(batch.action_next_at(seq, step).to_vec(), [1, 2]),
                    &device,
                );
                let want = agent.nets.world_model.rssm.img_step(&previous, action).deter;
                let got = start.deter.clone().slice([row..row + 1, 0..want.dims()[1]]);
                let (want, got): (Vec<f32>, Vec<f32>) = (
                    want.into_data().try_to_vec().unwrap(),
                    got.into_data().try_to_vec().unwrap(),
                );
                for (w, g) in want.iter().zip(&got) {
                    assert!((w - g).abs() < 1e-5, "step {step} sequence {seq}: {w} vs {g}");
                }
            }
        }
    }
}
