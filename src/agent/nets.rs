//! The actor and the critic of DreamerV3 (2023) for continuous actions, and
//! what the actor reads ([`ActorInput`]).
//!
//! Actions live in [-1, 1] per component here; environments with other
//! bounds are reached through [`crate::acting::to_env_action`].

use crate::model::activation::{sigmoid, tanh};
use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor, TensorData};

use crate::env::TaskRng;
use crate::model::ModelConfig;
use crate::model::dist::TwoHot;
use crate::model::policy_head::{half_log_two_pi_e, sample_with_entropy};
use crate::model::shared::{Twice, head_twice};
use crate::model::world_model::Head;

/// The policy: Normal(tanh(mu), sigma) per action component, with
/// sigma = 0.9 sigmoid(s + 2) + 0.1.
#[derive(Module, Debug)]
pub struct Actor {
    head: Head,
    pub action_dim: usize,
}

/// The policy's distribution for a batch: means and standard deviations
/// [B, action_dim].
#[derive(Clone, Debug)]
pub struct ActionDist {
    pub mean: Tensor<2>,
    pub std: Tensor<2>,
}

impl ActionDist {
    /// A reparameterised sample (gradients flow to mean and std).
    pub fn sample(&self) -> Tensor<2> {
        self.sample_with(Tensor::random(
            self.mean.dims(),
            Distribution::Normal(0.0, 1.0),
            &self.mean.device(),
        ))
    }

    /// The reparameterised sample for given standard normal `noise`.
    pub fn sample_with(&self, noise: Tensor<2>) -> Tensor<2> {
        self.mean.clone() + self.std.clone() * noise
    }

    /// Entropy summed over action components [B].
    pub fn entropy(&self) -> Tensor<1> {
        let [b, _] = self.std.dims();
        self.std
            .clone()
            .log()
            .add_scalar(half_log_two_pi_e())
            .sum_dim(1)
            .reshape([b])
    }
}

impl Actor {
    pub fn new(config: &ModelConfig, features: usize, action_dim: usize, rng: &mut TaskRng, device: &Device) -> Self {
        Self {
            head: Head::new(features, config.units, config.layers, 2 * action_dim, 1.0, rng, device),
            action_dim,
        }
    }

    pub fn forward(&self, features: Tensor<2>) -> ActionDist {
        let [b, _] = features.dims();
        let out = self.head.forward(features);
        let mean = tanh(out.clone().slice([0..b, 0..self.action_dim]));
        let raw_std = out.slice([0..b, self.action_dim..2 * self.action_dim]);
        let std = sigmoid(raw_std.add_scalar(2.0)).mul_scalar(0.9).add_scalar(0.1);
        ActionDist { mean, std }
    }

    /// An imagined decision for standard normal draws `noise` [B,
    /// action_dim]: `forward(features).sample_with(noise)` and that
    /// distribution's entropy, in one operation after the head's layers
    /// (`model::policy_head`).
    pub fn decide(&self, features: Tensor<2>, noise: Tensor<2>) -> Decision {
        let [b, _] = features.dims();
        let a = self.action_dim;
        let out = sample_with_entropy(self.head.forward(features), noise);
        Decision {
            action: out.clone().slice([0..b, 0..a]),
            entropy: out.slice([0..b, a..a + 1]),
        }
    }
}

/// An action drawn from the policy [B, action_dim] and the entropy of the
/// distribution it was drawn from [B, 1], both differentiable with respect
/// to the actor's input and weights.
#[derive(Clone, Debug)]
pub struct Decision {
    pub action: Tensor<2>,
    pub entropy: Tensor<2>,
}

/// The critic: a two-hot distribution over symlog-spaced returns.
#[derive(Module, Debug)]
pub struct Critic {
    head: Head,
    bins: usize,
}

impl Critic {
    pub fn new(config: &ModelConfig, features: usize, rng: &mut TaskRng, device: &Device) -> Self {
        // The output layer starts at zero, as the reference's.
        Self {
            head: Head::new(features, config.units, config.layers, config.bins, 0.0, rng, device),
            bins: config.bins,
        }
    }

    pub fn two_hot(&self) -> TwoHot {
        TwoHot::new(self.bins, -20.0, 20.0)
    }

    pub fn logits(&self, features: Tensor<2>) -> Tensor<2> {
        self.head.forward(features)
    }

    /// Expected return [B].
    pub fn value(&self, features: Tensor<2>) -> Tensor<1> {
        self.two_hot().mean(self.logits(features))
    }

    /// The logits of `features` [R, F] for the behaviour update's two
    /// losses, from one forward pass ([`head_twice`]): for the actor's, the
    /// gradient reaching the features and not the critic; for the critic's
    /// own, of the first `rows` rows, the gradient reaching the critic and
    /// not the features.
    pub fn logits_twice(&self, features: Tensor<2>, rows: usize) -> Twice {
        head_twice(&self.head, features, rows)
    }
}

/// What an actor's network reads besides the latent features: the pending
/// actions it was built to read (Extended's), flattened oldest first and
/// zero-padded to `pending_width` numbers; 0 for an actor that reads the
/// latent alone. The one place where an actor's input is put together, for
/// imagination in training, for acting and for the TUI's probe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActorInput {
    pub pending_width: usize,
}

impl ActorInput {
    /// The input [N, F + pending_width] from the features [N, F] and the
    /// actions read, as column blocks [N, k x action_dim] (oldest first; at
    /// most `pending_width` numbers in all): ignored by an actor that reads
    /// none.
    pub fn build(&self, features: Tensor<2>, actions: &[Tensor<2>]) -> Tensor<2> {
        if self.pending_width == 0 {
            return features;
        }
        let n = features.dims()[0];
        let used: usize = actions.iter().map(|a| a.dims()[1]).sum();
        let mut parts = vec![features];
        parts.extend(actions.iter().cloned());
        if self.pending_width > used {
            parts.push(Tensor::zeros([n, self.pending_width - used], &parts[0].device()));
        }
        Tensor::cat(parts, 1)
    }

    /// [`ActorInput::build`] from the actions read by each row, as numbers
    /// (`read[i]` for row i of `features`, at most `pending_width` of them).
    pub fn build_rows(&self, features: Tensor<2>, read: &[&[f32]]) -> Tensor<2> {
        if self.pending_width == 0 {
            return features;
        }
        let width = self.pending_width;
        let mut values = Vec::with_capacity(read.len() * width);
        for row in read {
            values.extend_from_slice(row);
            values.extend(std::iter::repeat_n(0.0, width - row.len()));
        }
        let actions = Tensor::from_data(TensorData::new(values, [read.len(), width]), &features.device());
        Tensor::cat(vec![features, actions], 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entropy_of_a_normal_by_hand() {
        let device = Device::flex();
        let dist = ActionDist {
            mean: Tensor::zeros([1, 2], &device),
            std: Tensor::ones([1, 2], &device).mul_scalar(0.5),
        };
        let want = 2.0 * (0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + 0.5f64.ln());
        let got = dist.entropy().into_scalar::<f32>();
        assert!((f64::from(got) - want).abs() < 1e-5, "{got} vs {want}");
    }

    #[test]
    fn a_decision_is_the_distribution_s_sample_and_entropy() {
        use rand::SeedableRng;
        let device = Device::flex();
        let config = ModelConfig::for_tests();
        let actor = Actor::new(&config, 5, 3, &mut TaskRng::seed_from_u64(2), &device);
        let features = Tensor::<2>::random([4, 5], Distribution::Normal(0.0, 1.0), &device);
        let noise = Tensor::<2>::random([4, 3], Distribution::Normal(0.0, 1.0), &device);
        let decision = actor.decide(features.clone(), noise.clone());
        let dist = actor.forward(features);
        let tolerance = burn::tensor::Tolerance::<f32>::absolute(1e-6);
        decision
            .action
            .into_data()
            .assert_approx_eq::<f32>(&dist.sample_with(noise).into_data(), tolerance);
        decision
            .entropy
            .reshape([4])
            .into_data()
            .assert_approx_eq::<f32>(&dist.entropy().into_data(), tolerance);
    }

    #[test]
    fn actor_inputs_pad_the_actions_read_and_agree_from_tensors_and_rows() {
        let device = Device::flex();
        let features = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0, 4.0], [2, 2]), &device);
        let input = ActorInput { pending_width: 4 };
        let rows = input.build_rows(features.clone(), &[&[0.5, 0.25], &[]]);
        let want = vec![1.0f32, 2.0, 0.5, 0.25, 0.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0];
        assert_eq!(rows.clone().into_data().try_to_vec::<f32>().unwrap(), want);
        let block = Tensor::<2>::from_data(TensorData::new(vec![0.5f32, 0.25, 0.0, 0.0], [2, 2]), &device);
        assert_eq!(
            input.build(features.clone(), std::slice::from_ref(&block)).into_data(),
            rows.into_data()
        );
        let none = ActorInput { pending_width: 0 };
        assert_eq!(
            none.build(features.clone(), &[block]).into_data(),
            features.clone().into_data()
        );
        assert_eq!(none.build_rows(features.clone(), &[&[], &[]]).dims(), [2, 2]);
    }
}
