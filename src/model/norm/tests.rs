use super::*;
use crate::model::nets::layer_norm;
use burn::module::{Module, Param};
use burn::tensor::{Device, Distribution, Tolerance};

/// A LayerNorm of `n` with a scale and shift away from 1 and 0.
fn norm(n: usize, device: &Device) -> LayerNorm {
    let mut norm = layer_norm(n, device);
    norm.gamma = Param::from_tensor(Tensor::random([n], Distribution::Uniform(0.5, 1.5), device));
    norm.beta = Some(Param::from_tensor(Tensor::random(
        [n],
        Distribution::Uniform(-0.5, 0.5),
        device,
    )));
    norm
}

/// The GRU step as it was written before the fused operation.
fn reference_gru(gates: Tensor<2>, norm: &LayerNorm, h: Tensor<2>) -> Tensor<2> {
    use burn::tensor::activation::sigmoid;
    let parts = norm.forward(gates);
    let [reset, candidate, update]: [Tensor<2>; 3] = parts.chunk(3, 1).try_into().unwrap();
    let reset = sigmoid(reset);
    let candidate = (reset * candidate).tanh();
    let update = sigmoid(update.sub_scalar(1.0));
    update.clone() * candidate + update.neg().add_scalar(1.0) * h
}

fn tolerance() -> Tolerance<f32> {
    Tolerance::absolute(2e-5).set_relative(1e-4)
}

fn same(a: Tensor<1>, b: Tensor<1>) {
    a.into_data().assert_approx_eq::<f32>(&b.into_data(), tolerance());
}

fn same2(a: Tensor<2>, b: Tensor<2>) {
    a.into_data().assert_approx_eq::<f32>(&b.into_data(), tolerance());
}

/// Values and the gradients of the input, the scale and the shift against
/// burn's LayerNorm and SiLU, on `device`.
fn norm_silu_agrees_with_burn(device: Device) {
    // Rows of 40: whole 16-lane chunks and a tail.
    let norm = norm(40, &device);
    let x = Tensor::<2>::random([6, 40], Distribution::Normal(0.3, 2.0), &device).require_grad();
    let weights = Tensor::<2>::random([6, 40], Distribution::Normal(0.0, 1.0), &device);

    let y = norm_silu(x.clone(), &norm);
    let grads = (y.clone() * weights.clone()).sum().backward();
    let y_ref = burn::tensor::activation::silu(norm.forward(x.clone()));
    let grads_ref = (y_ref.clone() * weights).sum().backward();

    same2(y, y_ref);
    same2(x.grad(&grads).unwrap(), x.grad(&grads_ref).unwrap());
    let (gamma, beta) = (norm.gamma.val(), norm.beta.as_ref().unwrap().val());
    same(gamma.grad(&grads).unwrap(), gamma.grad(&grads_ref).unwrap());
    same(beta.grad(&grads).unwrap(), beta.grad(&grads_ref).unwrap());
}

/// The same for the GRU step, with the state's gradient too.
fn norm_gru_agrees_with_burn(device: Device) {
    let d = 19;
    let norm = norm(3 * d, &device);
    let gates = Tensor::<2>::random([5, 3 * d], Distribution::Normal(0.0, 1.5), &device).require_grad();
    let h = Tensor::<2>::random([5, d], Distribution::Uniform(-1.0, 1.0), &device).require_grad();
    let weights = Tensor::<2>::random([5, d], Distribution::Normal(0.0, 1.0), &device);

    let out = norm_gru(gates.clone(), &norm, h.clone());
    let grads = (out.clone() * weights.clone()).sum().backward();
    let out_ref = reference_gru(gates.clone(), &norm, h.clone());
    let grads_ref = (out_ref.clone() * weights).sum().backward();

    same2(out, out_ref);
    same2(gates.grad(&grads).unwrap(), gates.grad(&grads_ref).unwrap());
    same2(h.grad(&grads).unwrap(), h.grad(&grads_ref).unwrap());
    let (gamma, beta) = (norm.gamma.val(), norm.beta.as_ref().unwrap().val());
    same(gamma.grad(&grads).unwrap(), gamma.grad(&grads_ref).unwrap());
    same(beta.grad(&grads).unwrap(), beta.grad(&grads_ref).unwrap());
}

#[test]
fn norm_silu_matches_burn_on_flex_with_autodiff() {
    norm_silu_agrees_with_burn(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
fn norm_silu_matches_burn_on_ndarray_with_autodiff() {
    norm_silu_agrees_with_burn(Device::ndarray().autodiff());
}

#[test]
fn norm_gru_matches_burn_on_flex_with_autodiff() {
    norm_gru_agrees_with_burn(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
fn norm_gru_matches_burn_on_ndarray_with_autodiff() {
    norm_gru_agrees_with_burn(Device::ndarray().autodiff());
}

#[test]
fn without_autodiff_and_on_views_the_values_are_burns() {
    let device = Device::flex();
    let norm16 = norm(16, &device);
    // A permuted picture's channels (the convolutions' LayerNorm) and a
    // sliced view: neither is contiguous.
    let x = Tensor::<4>::random([2, 16, 3, 5], Distribution::Normal(0.0, 1.0), &device).permute([0, 2, 3, 1]);
    let want = burn::tensor::activation::silu(norm16.forward(x.clone()));
    norm_silu(x, &norm16)
        .into_data()
        .assert_approx_eq::<f32>(&want.into_data(), tolerance());
    let wide = Tensor::<2>::random([4, 40], Distribution::Normal(0.0, 1.0), &device);
    let view = wide.slice([0..4, 3..19]);
    let want = burn::tensor::activation::silu(norm16.forward(view.clone()));
    same2(norm_silu(view, &norm16), want);

    let norm9 = norm(9, &device);
    let gates = Tensor::<2>::random([4, 9], Distribution::Normal(0.0, 1.0), &device);
    let h = Tensor::<2>::random([4, 3], Distribution::Uniform(-1.0, 1.0), &device);
    same2(
        norm_gru(gates.clone(), &norm9, h.clone()),
        reference_gru(gates, &norm9, h),
    );
}

#[test]
fn untracked_inputs_get_no_gradient_and_tracked_ones_do() {
    // The actor reads the world model without parameter gradients: the
    // scale and shift are constants there, the input is not.
    let device = Device::flex().autodiff();
    let norm = norm(8, &device).no_grad();
    let x = Tensor::<2>::random([3, 8], Distribution::Normal(0.0, 1.0), &device).require_grad();
    let grads = norm_silu(x.clone(), &norm).sum().backward();
    assert!(x.grad(&grads).is_some());
    assert!(norm.gamma.val().grad(&grads).is_none());
}
