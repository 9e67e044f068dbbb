//! One forward pass, two graphs: a head evaluated once and differentiated
//! by two losses that read it differently.
//!
//! The behaviour update evaluates the critic on the imagined states twice:
//! for the actor's loss, whose gradient flows through the values to the
//! imagined states but must not train the critic, and for the critic's own
//! loss, whose gradient trains the critic but must not reach the states
//! (they are detached). Two forward passes give the two graphs; the numbers
//! are the same. [`head_twice`] computes them once, in no graph, and then
//! records each layer twice, in each graph its own node over the same
//! numbers (`dense::given`, [`norm_silu_given`]): the backward passes are
//! those of the two forward passes, to the bit, and the second forward
//! pass (a sixteenth of the tiny update's products) is not computed.

use burn::backend::Dispatch;
use burn::module::Module;
use burn::nn::LayerNorm;
use burn::tensor::Tensor;

use super::dense;
use super::norm::{FusedNorms, NORM_EPSILON, scale_and_shift};
use super::world_model::Head;

/// [`norm_silu`]'s forward pass as constants: its value and what its
/// backward pass reads, for [`norm_silu_given`] to record in one or more
/// graphs without computing it again (`head_twice`).
#[derive(Clone, Debug)]
pub struct NormSiluValues {
    pub y: Tensor<2>,
    xhat: Tensor<2>,
    s: Tensor<2>,
    rstd: Tensor<2>,
}

impl NormSiluValues {
    /// `silu(layer_norm(x))` of `x` [N, D] with `norm`'s scale and shift,
    /// recorded in no graph.
    pub fn new(x: Tensor<2>, norm: &LayerNorm) -> Self {
        let (gamma, beta) = scale_and_shift(norm);
        let (y, xhat, s, rstd) = <Dispatch as FusedNorms>::norm_silu_values(
            x.detach().into_dispatch(),
            gamma.detach().into_dispatch(),
            beta.detach().into_dispatch(),
            NORM_EPSILON,
        );
        Self {
            y: Tensor::from_dispatch(y),
            xhat: Tensor::from_dispatch(xhat),
            s: Tensor::from_dispatch(s),
            rstd: Tensor::from_dispatch(rstd),
        }
    }

    /// The first `rows` rows.
    pub fn first_rows(&self, rows: usize) -> Self {
        Self {
            y: first_rows(&self.y, rows),
            xhat: first_rows(&self.xhat, rows),
            s: first_rows(&self.s, rows),
            rstd: first_rows(&self.rstd, rows),
        }
    }
}

/// The first `rows` rows of `t` [R, C].
fn first_rows(t: &Tensor<2>, rows: usize) -> Tensor<2> {
    let columns = t.dims()[1];
    t.clone().slice([0..rows, 0..columns])
}

/// [`norm_silu`] of `x` whose forward pass is `values` (computed from the
/// same numbers): `values.y`, recorded as `norm_silu`'s node of the graph
/// `x` and `norm`'s parameters belong to.
pub fn norm_silu_given(x: Tensor<2>, norm: &LayerNorm, values: &NormSiluValues) -> Tensor<2> {
    let (gamma, beta) = scale_and_shift(norm);
    Tensor::from_dispatch(<Dispatch as FusedNorms>::norm_silu_given(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        values.y.clone().into_dispatch(),
        values.xhat.clone().into_dispatch(),
        values.s.clone().into_dispatch(),
        values.rstd.clone().into_dispatch(),
    ))
}

/// The logits of `head` on `x` [R, F] for two graphs, from one forward pass:
/// `inputs`, whose backward pass reaches `x` and none of the head's
/// parameters, and `params`, of the first `rows` rows (`rows` <= R) and
/// from `x` detached, whose backward pass reaches the parameters alone.
/// Each is, to the bit, what `head.clone().no_grad().forward(x)` and
/// `head.forward` of the first `rows` rows of `x.detach()` compute and
/// differentiate.
pub fn head_twice(head: &Head, x: Tensor<2>, rows: usize) -> Twice {
    let constant = head.clone().no_grad();
    let (body, out) = head.parts();
    let (constant_body, constant_out) = constant.parts();
    // The forward pass, in no graph: the constant head on the detached input.
    let mut h = x.clone().detach();
    let mut saved = Vec::with_capacity(body.len());
    for layer in constant_body {
        let (linear, norm) = layer.parts();
        let pre = dense::forward(linear, h);
        let values = NormSiluValues::new(pre.clone(), norm);
        h = values.y.clone();
        saved.push((pre, values));
    }
    let logits = dense::forward(constant_out, h);
    // The inputs' graph: the constant head's layers over `x`.
    let mut inputs = x.clone();
    for (layer, (pre, values)) in constant_body.iter().zip(&saved) {
        let (linear, norm) = layer.parts();
        inputs = norm_silu_given(dense::given(linear, inputs, pre.clone()), norm, values);
    }
    let inputs = dense::given(constant_out, inputs, logits.clone());
    // The parameters' graph: the head's own layers over the first rows of `x`, detached.
    let mut params = first_rows(&x.detach(), rows);
    for (layer, (pre, values)) in body.iter().zip(&saved) {
        let (linear, norm) = layer.parts();
        params = norm_silu_given(
            dense::given(linear, params, first_rows(pre, rows)),
            norm,
            &values.first_rows(rows),
        );
    }
    let params = dense::given(out, params, first_rows(&logits, rows));
    Twice { inputs, params }
}

/// [`head_twice`]'s two graphs over one forward pass.
pub struct Twice {
    /// [R, outputs]: differentiable in the input, not in the parameters.
    pub inputs: Tensor<2>,
    /// [rows, outputs]: differentiable in the parameters, not in the input.
    pub params: Tensor<2>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::TaskRng;
    use crate::model::optim::flat;
    use burn::optim::GradientsParams;
    use burn::tensor::{Device, Distribution};
    use rand::SeedableRng;

    fn values(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn both_graphs_are_the_two_forward_passes_to_the_bit_on_flex() {
        both_graphs_are_the_two_forward_passes(Device::flex().autodiff());
    }

    #[cfg(feature = "ndarray")]
    #[allow(deprecated)]
    #[test]
    fn both_graphs_are_the_two_forward_passes_to_the_bit_on_ndarray() {
        both_graphs_are_the_two_forward_passes(Device::ndarray().autodiff());
    }

    fn both_graphs_are_the_two_forward_passes(device: Device) {
        {
            let mut rng = TaskRng::seed_from_u64(9);
            let head = Head::new(5, 8, 2, 7, 1.0, &mut rng, &device);
            let (rows, all) = (4, 6);
            let x = Tensor::<2>::random([all, 5], Distribution::Normal(0.0, 1.0), &device);
            let on_inputs = Tensor::<2>::random([all, 7], Distribution::Normal(0.0, 1.0), &device);
            let on_params = Tensor::<2>::random([rows, 7], Distribution::Normal(0.0, 1.0), &device);

            // The two forward passes: the constant head on the tracked input,
            // the head on the first rows of the detached input.
            let x_ref = x.clone().require_grad();
            let inputs_ref = head.clone().no_grad().forward(x_ref.clone());
            let params_ref = head.forward(x.clone().slice([0..rows, 0..5]));
            let loss_ref =
                (inputs_ref.clone() * on_inputs.clone()).sum() + (params_ref.clone() * on_params.clone()).sum();
            let mut grads_ref = loss_ref.backward();
            let x_grad_ref = values(x_ref.grad_remove(&mut grads_ref).unwrap());
            let params_grads_ref = flat::gradients(&head, &GradientsParams::from_grads(grads_ref, &head));

            let x_twice = x.clone().require_grad();
            let twice = head_twice(&head, x_twice.clone(), rows);
            assert_eq!(values(twice.inputs.clone()), values(inputs_ref));
            assert_eq!(values(twice.params.clone()), values(params_ref));
            let loss = (twice.inputs * on_inputs).sum() + (twice.params * on_params).sum();
            let mut grads = loss.backward();
            assert_eq!(values(x_twice.grad_remove(&mut grads).unwrap()), x_grad_ref);
            let params_grads = flat::gradients(&head, &GradientsParams::from_grads(grads, &head));
            assert!(params_grads.iter().all(|g| !g.is_empty()));
            assert_eq!(params_grads, params_grads_ref);
        }
    }

    #[test]
    fn each_graph_reaches_only_its_own_side() {
        let device = Device::flex().autodiff();
        let head = Head::new(3, 4, 1, 2, 1.0, &mut TaskRng::seed_from_u64(2), &device);
        let x = Tensor::<2>::random([5, 3], Distribution::Normal(0.0, 1.0), &device).require_grad();
        // The inputs' graph: a gradient for x, none for the parameters.
        let mut grads = head_twice(&head, x.clone(), 3).inputs.sum().backward();
        assert!(x.grad_remove(&mut grads).is_some());
        assert!(
            flat::gradients(&head, &GradientsParams::from_grads(grads, &head))
                .iter()
                .all(Vec::is_empty)
        );
        // The parameters' graph: gradients for every parameter, none for x.
        let mut grads = head_twice(&head, x.clone(), 3).params.sum().backward();
        assert!(x.grad_remove(&mut grads).is_none());
        assert!(
            flat::gradients(&head, &GradientsParams::from_grads(grads, &head))
                .iter()
                .all(|g| !g.is_empty())
        );
    }
}
