use super::*;
use burn::module::{Module, Param};
use burn::tensor::{Device, Distribution};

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

/// The products read views where they lie (no copy first): the values and
/// every gradient, through a slice of rows at an offset, a slice of
/// columns and a transpose, are burn's.
#[test]
fn with_autodiff_through_views_the_values_and_gradients_are_burns() {
    let device = Device::flex().autodiff();
    let layer = layer(16, 9, true, &device);
    let whole = Tensor::<2>::random([12, 40], Distribution::Normal(0.0, 1.0), &device).require_grad();
    let tall = Tensor::<2>::random([16, 7], Distribution::Normal(0.0, 1.0), &device).require_grad();
    // Each backward pass consumes the graph's steps, the view's included:
    // each pass gets a view of its own.
    let views: [(&str, &dyn Fn() -> Tensor<2>); 3] = [
        ("rows 5..12, columns 8..24", &|| whole.clone().slice([5..12, 8..24])),
        ("rows 0..3, columns 0..16", &|| whole.clone().slice([0..3, 0..16])),
        ("transposed", &|| tall.clone().transpose()),
    ];
    for (what, view) in views {
        let weights = Tensor::<2>::random([view().dims()[0], 9], Distribution::Normal(0.0, 1.0), &device);
        let y = forward(&layer, view());
        let grads = (y.clone() * weights.clone()).sum().backward();
        let y_ref = layer.forward(view());
        let grads_ref = (y_ref.clone() * weights).sum().backward();
        same(what, y, y_ref);
        for (name, input) in [("whole", &whole), ("tall", &tall)] {
            if let Some(g) = input.grad(&grads_ref) {
                same(&format!("{what}: d{name}"), input.grad(&grads).unwrap(), g);
            }
        }
        let w = layer.weight.val();
        same(
            &format!("{what}: dw"),
            w.grad(&grads).unwrap(),
            w.grad(&grads_ref).unwrap(),
        );
    }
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
