use super::*;
use burn::tensor::{Device, Distribution, TensorData, Tolerance};

/// The loss as the world model composed it before.
fn composed(pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let n = pred.dims()[0];
    (pred - target).square().sum_dim(1).reshape([n])
}

/// Values and both inputs' gradients against the composed form, for rows
/// shorter than a lane block, with a tail, and long (a picture's).
fn agrees(device: Device) {
    let tolerance = Tolerance::<f32>::absolute(1e-5).set_relative(1e-5);
    for [n, d] in [[3, 5], [4, 37], [2, 12288]] {
        let pred = Tensor::<2>::random([n, d], Distribution::Normal(0.0, 1.0), &device);
        let target = Tensor::<2>::random([n, d], Distribution::Normal(0.5, 1.0), &device);
        let weights = Tensor::<1>::random([n], Distribution::Normal(0.0, 1.0), &device);
        let run = |f: fn(Tensor<2>, Tensor<2>) -> Tensor<1>| {
            let (p, t) = (pred.clone().require_grad(), target.clone().require_grad());
            let y = f(p.clone(), t.clone());
            let grads = (y.clone() * weights.clone()).sum().backward();
            let grad = |x: &Tensor<2>| x.grad(&grads).expect("a gradient").into_data();
            (y.into_data(), grad(&p), grad(&t))
        };
        let (y, d_pred, d_target) = run(squared_error_rows);
        let (y_ref, d_pred_ref, d_target_ref) = run(composed);
        y.assert_approx_eq::<f32>(&y_ref, tolerance);
        d_pred.assert_approx_eq::<f32>(&d_pred_ref, tolerance);
        d_target.assert_approx_eq::<f32>(&d_target_ref, tolerance);
    }
}

#[test]
fn the_fused_squared_error_matches_the_composed_one_on_flex() {
    agrees(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
#[allow(deprecated)]
fn the_fused_squared_error_matches_the_composed_one_on_ndarray() {
    agrees(Device::ndarray().autodiff());
}

/// The decoder's use: the target is a constant, and only the prediction
/// gets a gradient; without autodiff the values are the same.
#[test]
fn an_untracked_target_gets_no_gradient_and_plain_flex_agrees() {
    let device = Device::flex();
    let pred = Tensor::<2>::from_floats([[1.0, 2.0, 3.0], [0.0, -1.0, 0.5]], &device);
    let target = Tensor::<2>::from_floats([[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]], &device);
    let sums = squared_error_rows(pred.clone(), target.clone()).into_data();
    sums.assert_approx_eq::<f32>(&TensorData::from([8.0f32, 1.25]), Tolerance::absolute(1e-6));

    let tracked = Device::flex().autodiff();
    let pred = Tensor::<2>::from_data(pred.into_data(), &tracked).require_grad();
    let target = Tensor::<2>::from_data(target.into_data(), &tracked);
    let grads = squared_error_rows(pred.clone(), target.clone()).sum().backward();
    let grad = pred.grad(&grads).expect("a gradient").into_data();
    grad.assert_approx_eq::<f32>(
        &TensorData::from([[0.0f32, 4.0, 4.0], [0.0, -2.0, 1.0]]),
        Tolerance::absolute(1e-6),
    );
    assert!(target.grad(&grads).is_none());
}
