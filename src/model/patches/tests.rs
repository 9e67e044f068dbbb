use super::*;
use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2dConfig, ConvTranspose2dConfig};
use burn::tensor::{Device, Distribution};

const GEOMETRY: Patches = Patches {
    kernel: 4,
    stride: 2,
    padding: 1,
};

/// `a` and `b` agree to 1e-4, absolute plus relative (sums of up to a few
/// hundred products, in another order than burn's).
fn same<const D: usize>(what: &str, a: Tensor<D>, b: Tensor<D>) {
    assert_eq!(a.dims(), b.dims(), "{what}: shapes");
    let a = a.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    let b = b.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(
            (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
            "{what}[{i}]: {x} here, {y} by burn"
        );
    }
}

fn random<const D: usize>(dims: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::random(dims, Distribution::Normal(0.0, 1.0), device)
}

/// burn's `Conv2d` with `geometry` and random weights (and bias).
fn burn_conv(c: usize, o: usize, geometry: Patches, bias: bool, device: &Device) -> Conv2d {
    let k = geometry.kernel;
    let p = geometry.padding;
    let mut conv = Conv2dConfig::new([c, o], [k, k])
        .with_stride([geometry.stride; 2])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(bias)
        .init(device);
    conv.weight = Param::from_tensor(random([o, c, k, k], device));
    if let Some(b) = conv.bias.as_mut() {
        *b = Param::from_tensor(random([o], device));
    }
    conv
}

fn burn_deconv(c: usize, o: usize, geometry: Patches, bias: bool, device: &Device) -> ConvTranspose2d {
    let k = geometry.kernel;
    let mut deconv = ConvTranspose2dConfig::new([c, o], [k, k])
        .with_stride([geometry.stride; 2])
        .with_padding([geometry.padding; 2])
        .with_bias(bias)
        .init(device);
    deconv.weight = Param::from_tensor(random([c, o, k, k], device));
    if let Some(b) = deconv.bias.as_mut() {
        *b = Param::from_tensor(random([o], device));
    }
    deconv
}

/// [N, H, W, C] to burn's [N, C, H, W] and back.
fn nchw(x: Tensor<4>) -> Tensor<4> {
    x.permute([0, 3, 1, 2])
}
fn nhwc(x: Tensor<4>) -> Tensor<4> {
    x.permute([0, 2, 3, 1])
}

/// Values and the gradients of input, weight and bias of both
/// convolutions against burn's layers, on `device` (with autodiff), for
/// the encoder's geometry and others (odd sizes, stride 1, no padding).
fn convolutions_agree_with_burn(device: Device) {
    let cases = [
        ([2, 8, 8, 3], 5, GEOMETRY, false),
        ([3, 6, 10, 4], 2, GEOMETRY, true),
        (
            [1, 5, 7, 2],
            3,
            Patches {
                kernel: 3,
                stride: 1,
                padding: 1,
            },
            true,
        ),
        (
            [2, 7, 7, 3],
            4,
            Patches {
                kernel: 2,
                stride: 2,
                padding: 0,
            },
            false,
        ),
    ];
    for (dims, o, geometry, with_bias) in cases {
        let [n, h, w, c] = dims;
        let what = format!("{dims:?} -> {o}, {geometry:?}, bias {with_bias}");

        let conv = burn_conv(c, o, geometry, with_bias, &device);
        let x = random(dims, &device).require_grad();
        let y = conv2d(&conv, x.clone(), geometry);
        let y_ref = nhwc(conv.forward(nchw(x.clone())));
        let bias = conv.bias.as_ref().map(|b| b.val());
        agree(&format!("conv {what}"), (x, y, y_ref), conv.weight.val(), bias);

        // The transposed convolution grows the convolution's output back.
        let small = [n, geometry.positions(h), geometry.positions(w), c];
        let deconv = burn_deconv(c, o, geometry, with_bias, &device);
        let x = random(small, &device).require_grad();
        let y = conv_transpose2d(&deconv, x.clone(), geometry);
        let y_ref = nhwc(deconv.forward(nchw(x.clone())));
        let bias = deconv.bias.as_ref().map(|b| b.val());
        agree(&format!("deconv {what}"), (x, y, y_ref), deconv.weight.val(), bias);
    }
}

/// `y` (ours) against `y_ref` (burn's), both of input `x`: the values,
/// and the gradients of `x`, the kernel and the bias of a weighted sum.
fn agree(what: &str, (x, y, y_ref): (Tensor<4>, Tensor<4>, Tensor<4>), kernel: Tensor<4>, bias: Option<Tensor<1>>) {
    let weights = random(y_ref.dims(), &y_ref.device());
    let grads = (y.clone() * weights.clone()).sum().backward();
    let grads_ref = (y_ref.clone() * weights).sum().backward();
    same(&format!("{what}: y"), y, y_ref);
    same(
        &format!("{what}: dx"),
        x.grad(&grads).unwrap(),
        x.grad(&grads_ref).unwrap(),
    );
    same(
        &format!("{what}: dw"),
        kernel.grad(&grads).unwrap(),
        kernel.grad(&grads_ref).unwrap(),
    );
    if let Some(b) = bias {
        same(
            &format!("{what}: db"),
            b.grad(&grads).unwrap(),
            b.grad(&grads_ref).unwrap(),
        );
    }
}

#[test]
fn convolutions_match_burn_on_flex_with_autodiff() {
    convolutions_agree_with_burn(Device::flex().autodiff());
}

#[cfg(feature = "ndarray")]
#[test]
fn convolutions_match_burn_on_ndarray_with_autodiff() {
    convolutions_agree_with_burn(Device::ndarray().autodiff());
}

/// flex's kernels and the composition of burn's slices (the other
/// backends' path) give the same numbers.
#[test]
fn flex_kernels_match_the_composed_operations() {
    let device = Device::flex();
    for (dims, geometry) in [
        ([2, 8, 8, 3], GEOMETRY),
        ([1, 7, 5, 2], GEOMETRY),
        (
            [3, 4, 6, 1],
            Patches {
                kernel: 3,
                stride: 1,
                padding: 1,
            },
        ),
    ] {
        let x = random(dims, &device);
        let flex = im2col(x.clone(), geometry);
        let composed = Tensor::<2>::from_dispatch(composed::im2col::<Dispatch>(x.into_dispatch(), geometry));
        same(&format!("im2col {dims:?}"), flex.clone(), composed);

        let cols = random(flex.dims(), &device);
        let flex = col2im(cols.clone(), dims, geometry);
        let composed = Tensor::<4>::from_dispatch(composed::col2im::<Dispatch>(cols.into_dispatch(), dims, geometry));
        same(&format!("col2im {dims:?}"), flex, composed);
    }
}

/// Views (a permuted picture) are read as their values.
#[test]
fn a_permuted_view_is_read_as_its_values() {
    let device = Device::flex();
    let x = random([2, 3, 8, 8], &device);
    let view = x.clone().permute([0, 2, 3, 1]);
    let contiguous = Tensor::<4>::from_data(view.to_data(), &device);
    same("im2col of a view", im2col(view, GEOMETRY), im2col(contiguous, GEOMETRY));
}
