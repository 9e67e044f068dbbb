//! DreamerV3's lambda returns as one backend operation:
//! `R_t = r_t + gamma c_t ((1 - lambda) V_{t+1} + lambda R_{t+1})`, with
//! `R_T = V_T`, for rewards and continues [T, N] and values [T + 1, N].
//!
//! Composed of tensor operations the recursion is three slices and six
//! arithmetic operations per imagined step, each a graph node, and each
//! slice's backward pass a zero-filled [T, N] tensor with the gradient
//! written into one row: on the tiny model about 135 nodes per part of a
//! behaviour update, on rows of 64 numbers. Here it is one node; on flex
//! the recursion runs on the host (it is sequential over time and N is
//! small), forward and backward. Other backends compose burn's operations.
//!
//! The backward pass, for the gradient `g_t` of `R_t`: with `G_0 = g_0` and
//! `G_t = g_t + lambda gamma c_{t-1} G_{t-1}` (what reaches `R_t` from the
//! returns before it), `dr_t = G_t`, `dc_t = G_t gamma b_t` where `b_t` is
//! the bootstrap in brackets, `dV_{t+1} = G_t gamma c_t (1 - lambda)` for
//! `t < T - 1`, `dV_T = G_{T-1} gamma c_{T-1}`, and `dV_0 = 0`.

#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::Tensor;
use burn_flex::FlexTensor;

use super::flex::{all_f32, contiguous, f32_tensor};

/// The lambda returns [T, N] of `rewards` [T, N] (the reward on arriving in
/// each state 1..=T), `continues` [T, N] (each state's, times gamma its
/// discount) and `values` [T + 1, N] (the critic's, of states 0..=T).
pub fn lambda_returns(
    rewards: Tensor<2>,
    continues: Tensor<2>,
    values: Tensor<2>,
    gamma: f64,
    lambda: f64,
) -> Tensor<2> {
    let [t, n] = rewards.dims();
    assert!(t > 0, "lambda_returns: at least one step");
    assert_eq!(
        continues.dims(),
        [t, n],
        "lambda_returns: continues of the rewards' shape"
    );
    assert_eq!(
        values.dims(),
        [t + 1, n],
        "lambda_returns: one value more than rewards per row"
    );
    let discount = Discount { gamma, lambda };
    Tensor::from_dispatch(<Dispatch as FusedReturns>::lambda_returns(
        rewards.into_dispatch(),
        continues.into_dispatch(),
        values.into_dispatch(),
        discount,
    ))
}

/// The recursion's two constants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Discount {
    pub gamma: f64,
    pub lambda: f64,
}

impl Discount {
    /// `gamma`, `lambda` and `1 - lambda` as burn's `mul_scalar` takes them
    /// (each computed in f64, then cast), for the host recursion.
    fn scalars(self) -> (f32, f32, f32) {
        (self.gamma as f32, self.lambda as f32, (1.0 - self.lambda) as f32)
    }
}

/// The operations behind [`lambda_returns`]; the default bodies compose
/// burn's operations, flex computes on the host, autodiff records one node.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait FusedReturns: Backend {
    /// [T, N], [T, N], [T + 1, N] -> [T, N].
    fn lambda_returns(
        rewards: FloatTensor<Self>,
        continues: FloatTensor<Self>,
        values: FloatTensor<Self>,
        discount: Discount,
    ) -> FloatTensor<Self> {
        composed::lambda_returns::<Self>(rewards, continues, values, discount)
    }

    /// The gradients (rewards, continues, values) for the returns'
    /// gradient `grad` [T, N].
    fn lambda_returns_backward(
        continues: FloatTensor<Self>,
        values: FloatTensor<Self>,
        returns: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        discount: Discount,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        composed::lambda_returns_backward::<Self>(continues, values, returns, grad, discount)
    }
}

/// The operations as tensor operations (every backend but flex, and flex
/// for dtypes other than f32).
mod composed {
    use super::*;

    fn row<B: Backend>(x: &FloatTensor<B>, i: usize) -> FloatTensor<B> {
        let n = x.shape()[1];
        B::float_slice(x.clone(), &[(i..i + 1).into(), (0..n).into()])
    }

    pub fn lambda_returns<B: Backend>(
        rewards: FloatTensor<B>,
        continues: FloatTensor<B>,
        values: FloatTensor<B>,
        Discount { gamma, lambda }: Discount,
    ) -> FloatTensor<B> {
        let t = rewards.shape()[0];
        let mut next = row::<B>(&values, t);
        let mut out = Vec::with_capacity(t);
        for i in (0..t).rev() {
            let bootstrap = B::float_add(
                B::float_mul_scalar(row::<B>(&values, i + 1), (1.0 - lambda).into()),
                B::float_mul_scalar(next, lambda.into()),
            );
            let discounted = B::float_mul_scalar(row::<B>(&continues, i), gamma.into());
            next = B::float_add(row::<B>(&rewards, i), B::float_mul(discounted, bootstrap));
            out.push(next.clone());
        }
        out.reverse();
        B::float_cat(out, 0)
    }

    /// The bootstraps `b_t` [T, N] from the returns and the values.
    fn bootstraps<B: Backend>(values: &FloatTensor<B>, returns: &FloatTensor<B>, lambda: f64) -> FloatTensor<B> {
        let shape = returns.shape();
        let (t, n) = (shape[0], shape[1]);
        let later_values = B::float_slice(values.clone(), &[(1..t + 1).into(), (0..n).into()]);
        // R_{t+1} for t < T - 1, then V_T.
        let later_returns = B::float_cat(
            vec![
                B::float_slice(returns.clone(), &[(1..t).into(), (0..n).into()]),
                row::<B>(values, t),
            ],
            0,
        );
        B::float_add(
            B::float_mul_scalar(later_values, (1.0 - lambda).into()),
            B::float_mul_scalar(later_returns, lambda.into()),
        )
    }

    pub fn lambda_returns_backward<B: Backend>(
        continues: FloatTensor<B>,
        values: FloatTensor<B>,
        returns: FloatTensor<B>,
        grad: FloatTensor<B>,
        Discount { gamma, lambda }: Discount,
    ) -> (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>) {
        let shape = grad.shape();
        let (t, n) = (shape[0], shape[1]);
        let (device, dtype) = (grad.device(), grad.dtype());
        // G_t, forward in time.
        let mut carried: Vec<FloatTensor<B>> = Vec::with_capacity(t);
        for i in 0..t {
            let g = row::<B>(&grad, i);
            let g = match carried.last() {
                Some(previous) => {
                    let c = B::float_mul_scalar(row::<B>(&continues, i - 1), (lambda * gamma).into());
                    B::float_add(g, B::float_mul(c, previous.clone()))
                }
                None => g,
            };
            carried.push(g);
        }
        let d_rewards = B::float_cat(carried, 0);
        let gc = B::float_mul_scalar(B::float_mul(d_rewards.clone(), continues), gamma.into());
        let d_continues = B::float_mul(
            B::float_mul_scalar(d_rewards.clone(), gamma.into()),
            bootstraps::<B>(&values, &returns, lambda),
        );
        // dV_{t+1} = G_t gamma c_t (1 - lambda), and for V_T the lambda
        // share too; dV_0 = 0.
        let mut later = B::float_mul_scalar(gc.clone(), (1.0 - lambda).into());
        let last = B::float_slice(gc, &[(t - 1..t).into(), (0..n).into()]);
        let last_extra = B::float_mul_scalar(last, lambda.into());
        let zeros_before = B::float_zeros([t - 1, n].into(), &device, dtype.into());
        later = B::float_add(later, B::float_cat(vec![zeros_before, last_extra], 0));
        let first = B::float_zeros([1, n].into(), &device, dtype.into());
        let d_values = B::float_cat(vec![first, later], 0);
        (d_rewards, d_continues, d_values)
    }
}

#[cfg(feature = "ndarray")]
impl FusedReturns for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl FusedReturns for burn::backend::Cube {}

impl FusedReturns for Flex {
    fn lambda_returns(
        rewards: FlexTensor,
        continues: FlexTensor,
        values: FlexTensor,
        discount: Discount,
    ) -> FlexTensor {
        if !all_f32(&[&rewards, &continues, &values]) {
            return composed::lambda_returns::<Flex>(rewards, continues, values, discount);
        }
        let [r, c, v] = [rewards, continues, values].map(contiguous);
        let shape = r.shape();
        let (t, n) = (shape[0], shape[1]);
        let (r, c, v) = (r.storage::<f32>(), c.storage::<f32>(), v.storage::<f32>());
        let (gamma, lambda, keep) = discount.scalars();
        let mut out = vec![0.0f32; t * n];
        // The same operations in the same order as the composed form.
        for i in (0..t).rev() {
            for j in 0..n {
                let next = if i + 1 == t { v[t * n + j] } else { out[(i + 1) * n + j] };
                let bootstrap = v[(i + 1) * n + j] * keep + next * lambda;
                out[i * n + j] = r[i * n + j] + (c[i * n + j] * gamma) * bootstrap;
            }
        }
        f32_tensor(out, [t, n])
    }

    fn lambda_returns_backward(
        continues: FlexTensor,
        values: FlexTensor,
        returns: FlexTensor,
        grad: FlexTensor,
        discount: Discount,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        if !all_f32(&[&continues, &values, &returns, &grad]) {
            return composed::lambda_returns_backward::<Flex>(continues, values, returns, grad, discount);
        }
        let tensors = [continues, values, returns, grad].map(contiguous);
        let shape = tensors[3].shape();
        let (t, n) = (shape[0], shape[1]);
        let [c, v, big_r, g] = [0, 1, 2, 3].map(|i| tensors[i].storage::<f32>());
        let (gamma, lambda, keep) = discount.scalars();
        let (mut d_r, mut d_c, mut d_v) = (vec![0.0f32; t * n], vec![0.0f32; t * n], vec![0.0f32; (t + 1) * n]);
        for i in 0..t {
            for j in 0..n {
                let at = i * n + j;
                let carried = if i == 0 {
                    0.0
                } else {
                    lambda * gamma * c[at - n] * d_r[at - n]
                };
                let total = g[at] + carried;
                d_r[at] = total;
                let next = if i + 1 == t { v[t * n + j] } else { big_r[at + n] };
                let bootstrap = v[at + n] * keep + next * lambda;
                d_c[at] = total * gamma * bootstrap;
                let share = if i + 1 == t { 1.0 } else { keep };
                d_v[at + n] = total * gamma * c[at] * share;
            }
        }
        (
            f32_tensor(d_r, [t, n]),
            f32_tensor(d_c, [t, n]),
            f32_tensor(d_v, [t + 1, n]),
        )
    }
}

impl<B: Backend + FusedReturns, C: CheckpointStrategy> FusedReturns for Autodiff<B, C> {
    fn lambda_returns(
        rewards: FloatTensor<Self>,
        continues: FloatTensor<Self>,
        values: FloatTensor<Self>,
        discount: Discount,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct ReturnsBackward(Discount);

        impl<B: Backend + FusedReturns> Backward<B, 3> for ReturnsBackward {
            /// continues, values, returns.
            type State = [FloatTensor<B>; 3];

            fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
                let parents = ops.parents.map(|p| p.map(|node| node.id));
                let grad = grads.consume::<B>(&ops.node);
                let [continues, values, returns] = ops.state;
                let (d_rewards, d_continues, d_values) =
                    B::lambda_returns_backward(continues, values, returns, grad, self.0);
                for (parent, gradient) in parents.into_iter().zip([d_rewards, d_continues, d_values]) {
                    if let Some(id) = parent {
                        grads.register::<B>(id, gradient);
                    }
                }
            }
        }

        let (rewards, rewards_node) = rewards.into_parts();
        let (continues, continues_node) = continues.into_parts();
        let (values, values_node) = values.into_parts();
        let returns = B::lambda_returns(rewards, continues.clone(), values.clone(), discount);
        match ReturnsBackward(discount)
            .prepare::<C>([rewards_node, continues_node, values_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish([continues, values, returns.clone()], returns),
            OpsKind::UnTracked(prep) => prep.finish(returns),
        }
    }
}

#[cfg(test)]
mod tests;
