use super::*;
use burn::module::{Module, Param};
use burn::tensor::{Device, Distribution};
use std::panic::AssertUnwindSafe;

/// A layer [k, m] with random weights and, if asked, a random bias.
fn layer(k: usize, m: usize, bias: bool, device: &Device) -> Linear {
    Linear {
        weight: Param::from_tensor(Tensor::random([k, m], Distribution::Normal(0.0, 0.5), device)),
        bias: bias.then(|| Param::from_tensor(Tensor::random([m], Distribution::Uniform(-1.0, 1.0), device))),
    }
}

/// `a` and `b` agree to 1e-5, absolute plus relative.
fn same<const D: usize>(what: &str, a: Tensor<D>, b: Tensor<D>) {
    assert_eq!(a.dims(), b.dims(), "{what}: shapes");
    let a = a.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    let b = b.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(
            (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
            "{what}[{i}]: {x} here, {y} by burn"
        );
    }
}

/// Values and the gradients of the input, the weight and the bias against
/// `Linear::forward`, for two- and three-dimensional inputs, with and
/// without a bias, on `device`. Shapes whose products take gemm's
/// vectorised kernels and their tails (17 rows, 33 columns, depth 40) and
/// one that takes every thread (200 x 200 x 200).
fn linear_agrees_with_burn(device: Device) {
    for (rows, k, m) in [(17, 40, 33), (1, 3, 255), (200, 200, 200)] {
        for bias in [false, true] {
            let layer = layer(k, m, bias, &device);
            let x = Tensor::<2>::random([rows, k], Distribution::Normal(0.3, 2.0), &device).require_grad();
            let weights = Tensor::<2>::random([rows, m], Distribution::Normal(0.0, 1.0), &device);

            let y = forward(&layer, x.clone());
            let grads = (y.clone() * weights.clone()).sum().backward();
            let y_ref = layer.forward(x.clone());
            let grads_ref = (y_ref.clone() * weights).sum().backward();

            same("y", y, y_ref);
            same("dx", x.grad(&grads).unwrap(), x.grad(&grads_ref).unwrap());
            let w = layer.weight.val();
            same("dw", w.grad(&grads).unwrap(), w.grad(&grads_ref).unwrap());
            if let Some(b) = &layer.bias {
                let b = b.val();
                same("db", b.grad(&grads).unwrap(), b.grad(&grads_ref).unwrap());
            }
        }
    }
    // [B, T, K]: rows of every leading index.
    let layer = layer(6, 5, true, &device);
    let x = Tensor::<3>::random([2, 3, 6], Distribution::Normal(0.0, 1.0), &device).require_grad();
    let y = forward(&layer, x.clone());
    let grads = y.clone().sum().backward();
    let y_ref = layer.forward(x.clone());
    let grads_ref = y_ref.clone().sum().backward();
    same("y [B, T, M]", y, y_ref);
    same("dx [B, T, K]", x.grad(&grads).unwrap(), x.grad(&grads_ref).unwrap());
}

#[test]
fn linear_matches_burn_on_flex_with_autodiff() {
    linear_agrees_with_burn(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
#[allow(deprecated)]
fn linear_matches_burn_on_ndarray_with_autodiff() {
    linear_agrees_with_burn(Device::ndarray().autodiff());
}

#[test]
fn without_autodiff_and_on_views_the_values_are_burns() {
    let device = Device::flex();
    let layer = layer(16, 7, true, &device);
    // A sliced view and a transposed one: neither is contiguous.
    let wide = Tensor::<2>::random([4, 40], Distribution::Normal(0.0, 1.0), &device);
    let view = wide.slice([0..4, 3..19]);
    same("view", forward(&layer, view.clone()), layer.forward(view));
    let tall = Tensor::<2>::random([16, 5], Distribution::Normal(0.0, 1.0), &device);
    let transposed = tall.transpose();
    same(
        "transposed",
        forward(&layer, transposed.clone()),
        layer.forward(transposed),
    );
}

#[test]
fn untracked_weights_get_no_gradient_and_tracked_inputs_do() {
    // The actor reads the world model without parameter gradients: the
    // weight and bias are constants there, the input is not.
    let device = Device::flex().autodiff();
    let layer = layer(8, 4, true, &device).no_grad();
    let x = Tensor::<2>::random([3, 8], Distribution::Normal(0.0, 1.0), &device).require_grad();
    let grads = forward(&layer, x.clone()).sum().backward();
    assert!(x.grad(&grads).is_some());
    assert!(layer.weight.val().grad(&grads).is_none());
    assert!(layer.bias.as_ref().unwrap().val().grad(&grads).is_none());
    // And the other way round: a detached input, tracked weights.
    let layer = self::layer(8, 4, false, &device);
    let grads = forward(&layer, x.detach()).sum().backward();
    assert!(layer.weight.val().grad(&grads).is_some());
}

/// [`forward_cat`] against `Linear::forward` of the concatenation, in
/// value and in the gradients of both inputs and the weight: shapes with
/// gemm's tails (17 rows, 33 columns), the recurrent cell's split (the
/// state as the second input), one input of a single column (an action),
/// and products that take every thread (300 x [128, 128] x 300, forward
/// and backward).
fn linear_of_a_concatenation_agrees_with_burn(device: Device) {
    for (rows, ka, kb, m) in [(17, 24, 16, 33), (5, 1, 9, 8), (300, 128, 128, 300)] {
        let layer = layer(ka + kb, m, false, &device);
        let a = Tensor::<2>::random([rows, ka], Distribution::Normal(0.3, 2.0), &device).require_grad();
        let b = Tensor::<2>::random([rows, kb], Distribution::Normal(-0.2, 1.0), &device).require_grad();
        let weights = Tensor::<2>::random([rows, m], Distribution::Normal(0.0, 1.0), &device);

        let y = forward_cat(&layer, a.clone(), b.clone());
        let grads = (y.clone() * weights.clone()).sum().backward();
        let y_ref = layer.forward(Tensor::cat(vec![a.clone(), b.clone()], 1));
        let grads_ref = (y_ref.clone() * weights).sum().backward();

        same("y", y, y_ref);
        same("da", a.grad(&grads).unwrap(), a.grad(&grads_ref).unwrap());
        same("db", b.grad(&grads).unwrap(), b.grad(&grads_ref).unwrap());
        let w = layer.weight.val();
        same("dw", w.grad(&grads).unwrap(), w.grad(&grads_ref).unwrap());
    }
}

#[test]
fn linear_of_a_concatenation_matches_burn_on_flex_with_autodiff() {
    linear_of_a_concatenation_agrees_with_burn(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
#[allow(deprecated)]
fn linear_of_a_concatenation_matches_burn_on_ndarray_with_autodiff() {
    linear_of_a_concatenation_agrees_with_burn(Device::ndarray().autodiff());
}

#[test]
fn a_concatenation_of_views_and_untracked_weights() {
    // Views (a column slice, a transpose) are read as their values; with
    // the weight untracked only the inputs get gradients, and with the
    // inputs detached only the weight.
    let device = Device::flex().autodiff();
    let layer = layer(6 + 5, 4, false, &device);
    let wide = Tensor::<2>::random([3, 20], Distribution::Normal(0.0, 1.0), &device);
    let a = wide.slice([0..3, 7..13]);
    let b = Tensor::<2>::random([5, 3], Distribution::Normal(0.0, 1.0), &device).transpose();
    let y_ref = layer.forward(Tensor::cat(vec![a.clone(), b.clone()], 1));
    same("views", forward_cat(&layer, a.clone(), b.clone()), y_ref);

    let frozen = layer.clone().no_grad();
    let (a, b) = (a.require_grad(), b.require_grad());
    let grads = forward_cat(&frozen, a.clone(), b.clone()).sum().backward();
    assert!(a.grad(&grads).is_some() && b.grad(&grads).is_some());
    assert!(frozen.weight.val().grad(&grads).is_none());
    let grads = forward_cat(&layer, a.clone().detach(), b.detach()).sum().backward();
    assert!(layer.weight.val().grad(&grads).is_some());
}

#[test]
fn a_concatenation_needs_matching_shapes() {
    let device = Device::flex();
    let layer = layer(6, 4, false, &device);
    let a = Tensor::<2>::zeros([3, 2], &device);
    let wrong = std::panic::catch_unwind(AssertUnwindSafe(|| {
        forward_cat(&layer, a.clone(), Tensor::zeros([3, 3], &device))
    }));
    assert!(wrong.is_err(), "2 + 3 columns for a weight of 6 rows");
    let rows = std::panic::catch_unwind(AssertUnwindSafe(|| {
        forward_cat(&layer, a.clone(), Tensor::zeros([2, 4], &device))
    }));
    assert!(rows.is_err(), "3 rows and 2");
}
