use super::*;
use crate::model::activation::{sigmoid, tanh};
use burn::tensor::{Device, Distribution, Tolerance};

/// The head as `agent::nets::Actor` composed it before: tanh of the first
/// half, the shifted and scaled sigmoid of the second, the reparameterised
/// sample and the summed entropy, side by side.
fn composed(raw: Tensor<2>, noise: Tensor<2>) -> Tensor<2> {
    let [n, width] = raw.dims();
    let a = width / 2;
    let mean = tanh(raw.clone().slice([0..n, 0..a]));
    let sigma = sigmoid(raw.slice([0..n, a..width]).add_scalar(2.0))
        .mul_scalar(0.9)
        .add_scalar(0.1);
    let action = mean + sigma.clone() * noise;
    let entropy = sigma.log().add_scalar(half_log_two_pi_e()).sum_dim(1);
    Tensor::cat(vec![action, entropy], 1)
}

/// Values and the head output's gradient against the composed form, with
/// gradients reaching both the action and the entropy, for one action
/// component and for six, and for a head that saturates.
fn agrees(device: Device) {
    let tolerance = Tolerance::<f32>::absolute(1e-5).set_relative(1e-5);
    for (n, a, spread) in [(3, 1, 1.0), (70, 6, 1.0), (9, 2, 12.0)] {
        let raw = Tensor::<2>::random([n, 2 * a], Distribution::Normal(0.0, spread), &device);
        let noise = Tensor::<2>::random([n, a], Distribution::Normal(0.0, 1.0), &device);
        let weights = Tensor::<2>::random([n, a + 1], Distribution::Normal(0.0, 1.0), &device);
        let run = |f: &dyn Fn(Tensor<2>, Tensor<2>) -> Tensor<2>| {
            let input = raw.clone().require_grad();
            let y = f(input.clone(), noise.clone());
            let grads = (y.clone() * weights.clone()).sum().backward();
            (y.into_data(), input.grad(&grads).expect("a gradient").into_data())
        };
        let (y, grad) = run(&sample_with_entropy);
        let (y_ref, grad_ref) = run(&composed);
        eprintln!("{n} x {a}, spread {spread}");
        y.assert_approx_eq::<f32>(&y_ref, tolerance);
        grad.assert_approx_eq::<f32>(&grad_ref, tolerance);
    }
}

#[test]
fn the_fused_head_matches_the_composed_one_on_flex() {
    agrees(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
#[allow(deprecated)]
fn the_fused_head_matches_the_composed_one_on_ndarray() {
    agrees(Device::ndarray().autodiff());
}

/// By hand: u = 0, v = -2 give tanh 0 and sigmoid 1/2, so sigma = 0.55;
/// the action is 0.55 eps and the entropy ln 0.55 + ln(2 pi e) / 2. The
/// gradient of the action alone: du = 1, dv = 0.9 / 4 eps.
#[test]
fn one_component_by_hand() {
    let device = Device::flex().autodiff();
    let raw = Tensor::<2>::from_floats([[0.0, -2.0]], &device).require_grad();
    let noise = Tensor::<2>::from_floats([[2.0]], &device);
    let out = sample_with_entropy(raw.clone(), noise);
    let values = out.clone().into_data().to_vec::<f32>().unwrap();
    let sigma = 0.55f64;
    assert!((values[0] as f64 - 2.0 * sigma).abs() < 1e-6, "{values:?}");
    assert!(
        (values[1] as f64 - (sigma.ln() + half_log_two_pi_e())).abs() < 1e-6,
        "{values:?}"
    );
    let action = out.slice([0..1, 0..1]).sum();
    let grads = action.backward();
    let grad = raw.grad(&grads).unwrap().into_data().to_vec::<f32>().unwrap();
    assert!(
        (grad[0] - 1.0).abs() < 1e-6 && (grad[1] - 0.9 / 4.0 * 2.0).abs() < 1e-6,
        "{grad:?}"
    );
}

/// Without autodiff flex runs the activations' kernels and the composed
/// form's arithmetic in its order: the same numbers.
#[test]
fn flex_computes_the_composed_numbers() {
    let device = Device::flex();
    let raw = Tensor::<2>::random([40, 4], Distribution::Normal(0.0, 2.0), &device);
    let noise = Tensor::<2>::random([40, 2], Distribution::Normal(0.0, 1.0), &device);
    let fused = sample_with_entropy(raw.clone(), noise.clone());
    let reference = composed(raw, noise);
    let [n, _] = fused.dims();
    // The actions exactly; the entropies' sums to a rounding.
    assert_eq!(
        fused.clone().slice([0..n, 0..2]).into_data(),
        reference.clone().slice([0..n, 0..2]).into_data()
    );
    fused
        .slice([0..n, 2..3])
        .into_data()
        .assert_approx_eq::<f32>(&reference.slice([0..n, 2..3]).into_data(), Tolerance::absolute(1e-6));
}
