use super::*;
use burn::tensor::{Device, Distribution, Tolerance};

const DISCOUNT: Discount = Discount {
    gamma: 0.997,
    lambda: 0.95,
};

/// The recursion as it was written before, in tensor operations.
fn composed_returns(rewards: Tensor<2>, continues: Tensor<2>, values: Tensor<2>) -> Tensor<2> {
    let [t, n] = rewards.dims();
    let row = |x: &Tensor<2>, i: usize| x.clone().slice([i..i + 1, 0..n]);
    let mut next = row(&values, t);
    let mut out = Vec::with_capacity(t);
    for i in (0..t).rev() {
        let bootstrap = row(&values, i + 1).mul_scalar(1.0 - DISCOUNT.lambda) + next.mul_scalar(DISCOUNT.lambda);
        next = row(&rewards, i) + row(&continues, i).mul_scalar(DISCOUNT.gamma) * bootstrap;
        out.push(next.clone());
    }
    out.reverse();
    Tensor::cat(out, 0)
}

/// Values and the gradients of all three inputs against the composed
/// recursion, for one step and for several, with continues of 0 and 1.
fn agrees(device: Device) {
    let tolerance = Tolerance::<f32>::absolute(1e-5).set_relative(1e-5);
    for [t, n] in [[1, 3], [15, 70]] {
        let rewards = Tensor::<2>::random([t, n], Distribution::Normal(0.0, 1.0), &device);
        let continues = Tensor::<2>::random([t, n], Distribution::Uniform(0.0, 1.0), &device)
            .greater_elem(0.2)
            .float();
        let values = Tensor::<2>::random([t + 1, n], Distribution::Normal(0.0, 2.0), &device);
        let weights = Tensor::<2>::random([t, n], Distribution::Normal(0.0, 1.0), &device);
        let run = |f: &dyn Fn(Tensor<2>, Tensor<2>, Tensor<2>) -> Tensor<2>| {
            let inputs = [&rewards, &continues, &values].map(|x| x.clone().require_grad());
            let [r, c, v] = inputs.clone();
            let y = f(r, c, v);
            let grads = (y.clone() * weights.clone()).sum().backward();
            let grads = inputs.map(|x| x.grad(&grads).expect("a gradient").into_data());
            (y.into_data(), grads)
        };
        let (y, grads) = run(&|r, c, v| lambda_returns(r, c, v, DISCOUNT.gamma, DISCOUNT.lambda));
        let (y_ref, grads_ref) = run(&composed_returns);
        y.assert_approx_eq::<f32>(&y_ref, tolerance);
        for (name, (got, want)) in ["rewards", "continues", "values"]
            .iter()
            .zip(grads.iter().zip(&grads_ref))
        {
            eprintln!("{t} x {n}: the gradient of the {name}");
            got.assert_approx_eq::<f32>(want, tolerance);
        }
    }
}

#[test]
fn the_fused_returns_match_the_composed_ones_on_flex() {
    agrees(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
#[allow(deprecated)]
fn the_fused_returns_match_the_composed_ones_on_ndarray() {
    agrees(Device::ndarray().autodiff());
}

/// Without autodiff, flex's host recursion does the composed form's
/// operations in its order: the same numbers.
#[test]
fn flex_computes_the_composed_numbers() {
    let device = Device::flex();
    let rewards = Tensor::<2>::random([15, 33], Distribution::Normal(0.0, 1.0), &device);
    let continues = Tensor::<2>::random([15, 33], Distribution::Uniform(0.0, 1.0), &device);
    let values = Tensor::<2>::random([16, 33], Distribution::Normal(0.0, 3.0), &device);
    let fused = lambda_returns(
        rewards.clone(),
        continues.clone(),
        values.clone(),
        DISCOUNT.gamma,
        DISCOUNT.lambda,
    );
    assert_eq!(
        fused.into_data(),
        composed_returns(rewards, continues, values).into_data()
    );
}
