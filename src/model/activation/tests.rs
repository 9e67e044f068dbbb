use super::*;
use burn::tensor::{Device, Tolerance};

fn inputs(device: &Device) -> Tensor<2> {
    // Rows of 40: whole 16-lane chunks and a tail.
    let values: Vec<f32> = (0..240).map(|i| (i as f32 - 120.0) * 0.15).collect();
    Tensor::<1>::from_floats(values.as_slice(), device).reshape([6, 40])
}

/// 40 values evenly spaced in [-20, 20], as a two-hot head's bins.
fn bins(device: &Device) -> Tensor<1> {
    let values: Vec<f32> = (0..40).map(|i| -20.0 + 40.0 * i as f32 / 39.0).collect();
    Tensor::<1>::from_floats(values.as_slice(), device)
}

/// The fused operation against burn's, values and gradients, on `device`.
fn agrees_with_burn(device: Device) {
    let tolerance = Tolerance::<f32>::absolute(1e-6).set_relative(1e-5);
    for (name, fused, reference) in [
        (
            "sigmoid",
            sigmoid::<2> as fn(Tensor<2>) -> Tensor<2>,
            burn::tensor::activation::sigmoid::<2> as fn(Tensor<2>) -> Tensor<2>,
        ),
        ("silu", silu::<2>, burn::tensor::activation::silu::<2>),
        ("tanh", tanh::<2>, |x: Tensor<2>| x.tanh()),
        ("softmax", softmax::<2>, |x: Tensor<2>| {
            burn::tensor::activation::softmax(x, 1)
        }),
        ("log_softmax", log_softmax::<2>, |x: Tensor<2>| {
            burn::tensor::activation::log_softmax(x, 1)
        }),
        (
            "unimix_softmax",
            |x: Tensor<2>| unimix_softmax(x, 0.01),
            |x: Tensor<2>| {
                burn::tensor::activation::softmax(x, 1)
                    .mul_scalar(0.99)
                    .add_scalar(0.01 / 40.0)
            },
        ),
        (
            "softmax_expectation",
            |x: Tensor<2>| {
                let values = bins(&x.device());
                softmax_expectation(x, values)
            },
            |x: Tensor<2>| {
                let values = bins(&x.device()).unsqueeze_dim::<2>(0);
                (burn::tensor::activation::softmax(x, 1) * values).sum_dim(1)
            },
        ),
    ] {
        let weights = inputs(&device).cos();
        let x = inputs(&device).require_grad();
        let y = fused(x.clone());
        let grads = (y.clone() * weights.clone()).sum().backward();
        let grad = x.grad(&grads).expect("a gradient");

        let x_ref = inputs(&device).require_grad();
        let y_ref = reference(x_ref.clone());
        let grads_ref = (y_ref.clone() * weights).sum().backward();
        let grad_ref = x_ref.grad(&grads_ref).expect("a gradient");

        y.into_data().assert_approx_eq::<f32>(&y_ref.into_data(), tolerance);
        grad.into_data()
            .assert_approx_eq::<f32>(&grad_ref.into_data(), tolerance);
        eprintln!("{name} agrees");
    }
}

#[test]
fn fused_activations_match_burn_on_flex_with_autodiff() {
    agrees_with_burn(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
#[allow(deprecated)]
fn fused_activations_match_burn_on_ndarray_with_autodiff() {
    agrees_with_burn(Device::ndarray().autodiff());
}

#[test]
fn without_autodiff_flex_gives_the_same_values() {
    let device = Device::flex();
    let x = inputs(&device);
    let expected = burn::tensor::activation::silu(x.clone()).into_data();
    silu(x.clone())
        .into_data()
        .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-6).set_relative(1e-5));
    // A strided view (a GRU's gates are chunks of one tensor).
    let view = x.clone().slice([0..6, 2..27]);
    let expected = burn::tensor::activation::sigmoid(view.clone()).into_data();
    sigmoid(view.clone())
        .into_data()
        .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-6).set_relative(1e-5));
    let expected = burn::tensor::activation::log_softmax(view.clone(), 1).into_data();
    log_softmax(view)
        .into_data()
        .assert_approx_eq::<f32>(&expected, Tolerance::absolute(1e-5).set_relative(1e-5));
}
