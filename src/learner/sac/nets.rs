//! SAC's networks (Haarnoja et al. 2018, appendix D): a tanh-squashed
//! Gaussian actor and two Q critics, each a ReLU MLP, with PyTorch's
//! default initialisation (weights and biases uniform in +-1/sqrt(fan_in))
//! drawn from the run's seed, so every backend starts from the same
//! weights.

use crate::model::dense;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::{relu, softplus};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};

use crate::env::{TaskRng, stream_seed};
use crate::model::BaselineConfig;

/// The log standard deviation's bounds (as Stable-Baselines3 and the
/// authors' code clamp it).
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;

/// Sub-streams of the run's seed for each network's initial weights.
const ACTOR_STREAM: u64 = 11;
const CRITIC_STREAMS: [u64; 2] = [12, 13];

/// A linear layer initialised as PyTorch's `nn.Linear`.
fn linear(fan_in: usize, fan_out: usize, rng: &mut TaskRng, device: &Device) -> Linear {
    let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
    let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-bound..=bound)).collect() };
    let weight = draw(fan_in * fan_out);
    let bias = draw(fan_out);
    Linear {
        weight: Param::from_tensor(Tensor::from_data(TensorData::new(weight, [fan_in, fan_out]), device)),
        bias: Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(bias, [fan_out]),
            device,
        ))),
    }
}

/// Hidden ReLU layers, then a linear output layer.
#[derive(Module, Debug)]
pub struct ReluMlp {
    hidden: Vec<Linear>,
    output: Linear,
}

impl ReluMlp {
    pub fn new(input: usize, units: usize, layers: usize, output: usize, rng: &mut TaskRng, device: &Device) -> Self {
        let hidden = (0..layers)
            .map(|i| linear(if i == 0 { input } else { units }, units, rng, device))
            .collect();
        let last = if layers == 0 { input } else { units };
        Self {
            hidden,
            output: linear(last, output, rng, device),
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.hidden.iter().fold(x, |x, layer| relu(dense::forward(layer, x)));
        dense::forward(&self.output, x)
    }
}

/// The actor: the mean and log standard deviation of a Gaussian over the
/// pre-squash action u; the action is tanh(u).
#[derive(Module, Debug)]
pub struct GaussianActor {
    net: ReluMlp,
    pub action_dim: usize,
}

/// A batch of the actor's Gaussians [B, A].
#[derive(Clone, Debug)]
pub struct Squashed {
    pub mean: Tensor<2>,
    pub log_std: Tensor<2>,
}

impl Squashed {
    /// The reparameterised action tanh(mean + std * noise) and its
    /// log-probability [B] (summed over components, with the change of
    /// variables of the squash).
    pub fn sample_with(&self, noise: Tensor<2>) -> (Tensor<2>, Tensor<1>) {
        let std = self.log_std.clone().exp();
        let u = self.mean.clone() + std * noise.clone();
        let action = u.clone().tanh();
        (action, squashed_log_prob(u, noise, self.log_std.clone()))
    }
}

/// log pi(tanh(u)) for u = mean + std * noise, summed over components:
/// the Gaussian's log-density, -noise^2 / 2 - log std - log(2 pi) / 2,
/// less log(1 - tanh(u)^2), written 2 (log 2 - u - softplus(-2u)) so that
/// it stays finite where tanh saturates.
pub fn squashed_log_prob(u: Tensor<2>, noise: Tensor<2>, log_std: Tensor<2>) -> Tensor<1> {
    let half_log_two_pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
    let gaussian = noise.powi_scalar(2).mul_scalar(-0.5) - log_std - half_log_two_pi;
    let log_det =
        (u.clone().neg().add_scalar(std::f32::consts::LN_2) - softplus(u.mul_scalar(-2.0), 1.0)).mul_scalar(2.0);
    let [b, _] = gaussian.dims();
    (gaussian - log_det).sum_dim(1).reshape([b])
}

impl GaussianActor {
    pub fn new(input: usize, action_dim: usize, config: &BaselineConfig, rng: &mut TaskRng, device: &Device) -> Self {
        Self {
            net: ReluMlp::new(input, config.units, config.layers, 2 * action_dim, rng, device),
            action_dim,
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Squashed {
        let out = self.net.forward(x);
        let [b, _] = out.dims();
        let a = self.action_dim;
        Squashed {
            mean: out.clone().slice([0..b, 0..a]),
            log_std: out.slice([0..b, a..2 * a]).clamp(LOG_STD_MIN, LOG_STD_MAX),
        }
    }
}

/// A Q critic: Q(x, a) from the concatenated state features and action.
#[derive(Module, Debug)]
pub struct QNet {
    net: ReluMlp,
}

impl QNet {
    pub fn new(input: usize, action_dim: usize, config: &BaselineConfig, rng: &mut TaskRng, device: &Device) -> Self {
        Self {
            net: ReluMlp::new(input + action_dim, config.units, config.layers, 1, rng, device),
        }
    }

    /// Q values [B].
    pub fn forward(&self, x: Tensor<2>, action: Tensor<2>) -> Tensor<1> {
        let out = self.net.forward(Tensor::cat(vec![x, action], 1));
        let [b, _] = out.dims();
        out.reshape([b])
    }
}

/// The twin critics.
#[derive(Module, Debug)]
pub struct Critics {
    pub q1: QNet,
    pub q2: QNet,
}

impl Critics {
    /// Both critics' values [B] each.
    pub fn forward(&self, x: Tensor<2>, action: Tensor<2>) -> (Tensor<1>, Tensor<1>) {
        (self.q1.forward(x.clone(), action.clone()), self.q2.forward(x, action))
    }

    /// min(Q1, Q2) [B]: the twin-min that counters overestimation.
    pub fn min(&self, x: Tensor<2>, action: Tensor<2>) -> Tensor<1> {
        let (q1, q2) = self.forward(x, action);
        q1.min_pair(q2)
    }
}

/// log alpha [1] before the first update.
pub fn initial_log_alpha(config: &BaselineConfig, device: &Device) -> Param<Tensor<1>> {
    let log_alpha = (config.initial_alpha as f32).ln();
    Param::from_tensor(Tensor::from_data(TensorData::new(vec![log_alpha], [1]), device))
}

/// The temperature an update uses: the configuration's fixed one, or
/// exp(log alpha).
pub fn temperature(config: &BaselineConfig, log_alpha: &Param<Tensor<1>>) -> f32 {
    match config.fixed_alpha {
        Some(alpha) => alpha as f32,
        None => log_alpha.val().into_scalar::<f32>().exp(),
    }
}

/// Everything SAC learns: the actor, the critics, their Polyak-averaged
/// targets, and the log of the entropy temperature.
#[derive(Module, Debug)]
pub struct SacNets {
    pub actor: GaussianActor,
    pub critics: Critics,
    pub targets: Critics,
    /// log alpha [1].
    pub log_alpha: Param<Tensor<1>>,
}

impl SacNets {
    /// Fresh networks for states of `input` features and `action_dim`
    /// actions, from `seed` (the targets start as copies of the critics).
    pub fn new(input: usize, action_dim: usize, config: &BaselineConfig, seed: u64, device: &Device) -> Self {
        let mut rng = TaskRng::seed_from_u64(stream_seed(seed, ACTOR_STREAM));
        let actor = GaussianActor::new(input, action_dim, config, &mut rng, device);
        let critic = |stream: u64| {
            let mut rng = TaskRng::seed_from_u64(stream_seed(seed, stream));
            QNet::new(input, action_dim, config, &mut rng, device)
        };
        let critics = Critics {
            q1: critic(CRITIC_STREAMS[0]),
            q2: critic(CRITIC_STREAMS[1]),
        };
        Self {
            actor,
            targets: critics.clone().no_grad(),
            critics,
            log_alpha: initial_log_alpha(config, device),
        }
    }

    /// The temperature alpha.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.val().into_scalar::<f32>().exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(values: Vec<f32>, shape: [usize; 2]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(values, shape), &Device::flex())
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_squashed_log_probability_is_the_gaussians_less_the_jacobian() {
        // u = mean + std * noise for mean 0.5, log std -1 and ln 2, noise 0.3 and -1.2.
        let (mean, log_std, noise) = ([0.5f64, 0.5], [-1.0f64, 2f64.ln()], [0.3f64, -1.2]);
        let mut want = 0.0;
        for i in 0..2 {
            let u = mean[i] + log_std[i].exp() * noise[i];
            let gaussian = -0.5 * noise[i] * noise[i] - log_std[i] - 0.5 * (2.0 * std::f64::consts::PI).ln();
            want += gaussian - (1.0 - u.tanh().powi(2)).ln();
        }
        let dist = Squashed {
            mean: data(vec![0.5, 0.5], [1, 2]),
            log_std: data(vec![-1.0, 2f32.ln()], [1, 2]),
        };
        let (action, log_prob) = dist.sample_with(data(vec![0.3, -1.2], [1, 2]));
        let got = values(log_prob)[0] as f64;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        let a = values(action);
        assert!((a[0] as f64 - (0.5 + (-1f64).exp() * 0.3).tanh()).abs() < 1e-6);
        assert!((a[1] as f64 - (0.5 - 2.0 * 1.2f64).tanh()).abs() < 1e-6);
    }

    #[test]
    fn the_log_probability_stays_finite_where_tanh_saturates() {
        let u = data(vec![30.0, -30.0], [1, 2]);
        let lp = values(squashed_log_prob(
            u,
            data(vec![0.0, 0.0], [1, 2]),
            data(vec![0.0, 0.0], [1, 2]),
        ))[0];
        // log(1 - tanh(30)^2) = 2 (ln 2 - 30 - softplus(-60)) ~ -58.6 each.
        let want = 2.0 * (-0.5 * (2.0 * std::f32::consts::PI).ln()) - 2.0 * 2.0 * (std::f32::consts::LN_2 - 30.0);
        assert!(lp.is_finite() && (lp - want).abs() < 1e-3, "{lp} vs {want}");
    }

    #[test]
    fn the_same_seed_gives_the_same_networks_and_targets_copy_the_critics() {
        let config = BaselineConfig::default();
        let device = Device::flex();
        let a = SacNets::new(5, 2, &config, 3, &device);
        let b = SacNets::new(5, 2, &config, 3, &device);
        let x = data(vec![0.1, -0.2, 0.3, 0.0, 1.0], [1, 5]);
        let act = data(vec![0.5, -0.5], [1, 2]);
        assert_eq!(
            values(a.critics.q1.forward(x.clone(), act.clone())),
            values(b.critics.q1.forward(x.clone(), act.clone()))
        );
        assert_eq!(
            values(a.targets.q2.forward(x.clone(), act.clone())),
            values(a.critics.q2.forward(x.clone(), act.clone()))
        );
        assert_ne!(
            values(a.critics.q1.forward(x.clone(), act.clone())),
            values(a.critics.q2.forward(x, act))
        );
        assert!((a.alpha() - config.initial_alpha as f32).abs() < 1e-6);
    }
}
