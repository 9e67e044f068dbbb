//! Network building blocks with DreamerV3's conventions: linear layers
//! without bias before LayerNorm (eps 1e-3, learned scale and shift), SiLU,
//! and the reference initialisation (truncated normal in [-2, 2] with
//! fan-average scaling; output layers may start at zero).

use crate::model::dense;
use crate::model::norm::{NORM_EPSILON, norm_silu};
use burn::module::{Module, Param};
use burn::nn::{LayerNorm, LayerNormConfig, Linear};
use burn::tensor::{Device, Tensor, TensorData};
use rand_distr::{Distribution, StandardNormal};

use crate::env::TaskRng;

/// The standard deviation of a standard normal truncated to [-2, 2]: the
/// reference divides by it so that the truncated draws have the intended
/// spread.
const TRUNCATED_NORMAL_STD: f64 = 0.879_625_661_034_239_8;

/// Draws from a standard normal truncated to [-2, 2] (by rejection).
fn truncated_normal(rng: &mut TaskRng) -> f64 {
    loop {
        let z: f64 = StandardNormal.sample(rng);
        if z.abs() <= 2.0 {
            return z;
        }
    }
}

/// Weights [fan_in, fan_out] as DreamerV3 initialises them:
/// outscale * sqrt(1 / fan_avg) / 0.8796 * truncated normal.
pub fn dreamer_weights(fan_in: usize, fan_out: usize, outscale: f64, rng: &mut TaskRng) -> Vec<f32> {
    dreamer_values(fan_in * fan_out, fan_in, fan_out, outscale, rng)
}

/// `count` weights drawn as [`dreamer_weights`] draws them, for layers whose
/// fans are not their shape (a convolution's fans count the kernel area).
pub fn dreamer_values(count: usize, fan_in: usize, fan_out: usize, outscale: f64, rng: &mut TaskRng) -> Vec<f32> {
    let fan_avg = (fan_in + fan_out) as f64 / 2.0;
    let std = outscale * (1.0 / fan_avg).sqrt() / TRUNCATED_NORMAL_STD;
    (0..count)
        .map(|_| {
            if outscale == 0.0 {
                0.0
            } else {
                (std * truncated_normal(rng)) as f32
            }
        })
        .collect()
}

/// A linear layer with DreamerV3's initialisation; biases start at zero.
pub fn linear(fan_in: usize, fan_out: usize, bias: bool, outscale: f64, rng: &mut TaskRng, device: &Device) -> Linear {
    let weight = Tensor::<2>::from_data(
        TensorData::new(dreamer_weights(fan_in, fan_out, outscale, rng), [fan_in, fan_out]),
        device,
    );
    Linear {
        weight: Param::from_tensor(weight),
        bias: bias.then(|| Param::from_tensor(Tensor::<1>::zeros([fan_out], device))),
    }
}

/// DreamerV3's LayerNorm: eps 1e-3, learned scale and shift (starting at
/// 1 and 0).
///
/// The scale and shift are made here, as tensors: burn's
/// `LayerNormConfig::init` leaves them lazily initialised, and a lazy
/// parameter shares its pending state with its clones, so that
/// `module.clone().no_grad()` (the behaviour update's frozen copies) turned
/// off the original's gradients too. Until 2026-12-23 the critic's norms
/// were never trained that way (the behaviour update froze a clone of the
/// fresh critic before the critic's own first step);
/// `agent::tests::one_update_trains_every_parameter` keeps it so.
pub fn layer_norm(size: usize, device: &Device) -> LayerNorm {
    let mut norm = LayerNormConfig::new(size).with_epsilon(NORM_EPSILON).init(device);
    norm.gamma = Param::from_tensor(Tensor::ones([size], device));
    norm.beta = Some(Param::from_tensor(Tensor::zeros([size], device)));
    norm
}

/// Linear (no bias) -> LayerNorm -> SiLU.
#[derive(Module, Debug)]
pub struct DenseLayer {
    linear: Linear,
    norm: LayerNorm,
}

impl DenseLayer {
    pub fn new(fan_in: usize, fan_out: usize, rng: &mut TaskRng, device: &Device) -> Self {
        Self {
            linear: linear(fan_in, fan_out, false, 1.0, rng, device),
            norm: layer_norm(fan_out, device),
        }
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        norm_silu(dense::forward(&self.linear, x), &self.norm)
    }

    /// The linear layer and the norm.
    pub fn parts(&self) -> (&Linear, &LayerNorm) {
        (&self.linear, &self.norm)
    }
}

/// A stack of [`DenseLayer`]s of equal width.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<DenseLayer>,
}

impl Mlp {
    pub fn new(input: usize, units: usize, layers: usize, rng: &mut TaskRng, device: &Device) -> Self {
        let layers = (0..layers)
            .map(|i| DenseLayer::new(if i == 0 { input } else { units }, units, rng, device))
            .collect();
        Self { layers }
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.layers.iter().fold(x, |x, layer| layer.forward(x))
    }

    pub fn layers(&self) -> &[DenseLayer] {
        &self.layers
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn initial_weights_have_the_reference_spread() {
        let mut rng = TaskRng::seed_from_u64(0);
        let w = dreamer_weights(300, 100, 1.0, &mut rng);
        let n = w.len() as f64;
        let mean = w.iter().map(|v| *v as f64).sum::<f64>() / n;
        let std = (w.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
        // fan_avg = 200: the truncated draws are rescaled to std sqrt(1/200).
        let want = (1.0f64 / 200.0).sqrt();
        assert!((std / want - 1.0).abs() < 0.02, "{std} vs {want}");
        assert!(mean.abs() < 0.01 * want * 10.0);
        let bound = 2.0 * want / TRUNCATED_NORMAL_STD;
        assert!(w.iter().all(|v| (*v as f64).abs() <= bound + 1e-7));
        assert!(dreamer_weights(3, 4, 0.0, &mut rng).iter().all(|v| *v == 0.0));
    }

    #[test]
    fn an_mlp_maps_to_its_width() {
        let device = Device::flex();
        let mut rng = TaskRng::seed_from_u64(1);
        let mlp = Mlp::new(7, 16, 3, &mut rng, &device);
        let out = mlp.forward(Tensor::<2>::ones([5, 7], &device));
        assert_eq!(out.dims(), [5, 16]);
        // The same seed gives the same network.
        let again = Mlp::new(7, 16, 3, &mut TaskRng::seed_from_u64(1), &device);
        let x = Tensor::<2>::ones([1, 7], &device);
        assert_eq!(mlp.forward(x.clone()).into_data(), again.forward(x).into_data());
    }
}
