//! The fused norms in burn's own operations, for backends without kernels
//! of their own (and flex's tensors of other dtypes): the same values and
//! the same backward pass as the kernels, a few operations each.

use burn::backend::Backend;
use burn::backend::TensorMetadata;
use burn::backend::tensor::FloatTensor;
use burn::tensor::Slice;

type Four<B> = (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>, FloatTensor<B>);

fn last_dim<B: Backend>(x: &FloatTensor<B>) -> usize {
    x.shape().num_dims() - 1
}

/// `v` [n] shaped to broadcast over the last dimension of a tensor of `rank`.
fn broadcast<B: Backend>(v: FloatTensor<B>, rank: usize) -> FloatTensor<B> {
    let n = v.shape().num_elements();
    let mut dims = vec![1; rank];
    dims[rank - 1] = n;
    B::float_reshape(v, dims.into())
}

/// `1 - t`.
fn one_minus<B: Backend>(t: FloatTensor<B>) -> FloatTensor<B> {
    B::float_add_scalar(B::float_neg(t), 1.0.into())
}

/// `(xhat, rstd)` of the rows of `x`.
fn moments<B: Backend>(x: FloatTensor<B>, eps: f64) -> (FloatTensor<B>, FloatTensor<B>) {
    let last = last_dim::<B>(&x);
    let mean = B::float_mean_dim(x.clone(), last);
    let centered = B::float_sub(x, mean);
    let var = B::float_mean_dim(B::float_mul(centered.clone(), centered.clone()), last);
    let rstd = B::float_recip(B::float_sqrt(B::float_add_scalar(var, eps.into())));
    (B::float_mul(centered, rstd.clone()), rstd)
}

/// `gamma xhat + beta`.
fn affine<B: Backend>(xhat: FloatTensor<B>, gamma: FloatTensor<B>, beta: FloatTensor<B>) -> FloatTensor<B> {
    let rank = xhat.shape().num_dims();
    B::float_add(
        B::float_mul(xhat, broadcast::<B>(gamma, rank)),
        broadcast::<B>(beta, rank),
    )
}

/// The sum of all rows of `t` (its last dimension `n` kept): [n].
fn sum_rows<B: Backend>(t: FloatTensor<B>) -> FloatTensor<B> {
    let shape = t.shape();
    let n = shape[shape.num_dims() - 1];
    let rows = shape.num_elements() / n.max(1);
    let summed = B::float_sum_dim(B::float_reshape(t, [rows, n].into()), 0);
    B::float_reshape(summed, [n].into())
}

/// LayerNorm's backward pass from the gradient `dz` of its output:
/// `(dx, dgamma, dbeta)`.
fn layer_norm_backward<B: Backend>(
    xhat: FloatTensor<B>,
    rstd: FloatTensor<B>,
    gamma: FloatTensor<B>,
    dz: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>) {
    let (last, rank) = (last_dim::<B>(&xhat), xhat.shape().num_dims());
    let dgamma = sum_rows::<B>(B::float_mul(dz.clone(), xhat.clone()));
    let dbeta = sum_rows::<B>(dz.clone());
    let g = B::float_mul(dz, broadcast::<B>(gamma, rank));
    let mean_g = B::float_mean_dim(g.clone(), last);
    let mean_gx = B::float_mean_dim(B::float_mul(g.clone(), xhat.clone()), last);
    let inner = B::float_sub(B::float_sub(g, mean_g), B::float_mul(xhat, mean_gx));
    (B::float_mul(inner, rstd), dgamma, dbeta)
}

pub fn norm_silu_train<B: Backend>(
    x: FloatTensor<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    eps: f64,
) -> Four<B> {
    let (xhat, rstd) = moments::<B>(x, eps);
    let z = affine::<B>(xhat.clone(), gamma, beta);
    let s = B::sigmoid(z.clone());
    (B::float_mul(z, s.clone()), xhat, s, rstd)
}

pub fn norm_silu_backward<B: Backend>(
    xhat: FloatTensor<B>,
    s: FloatTensor<B>,
    rstd: FloatTensor<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    grad: FloatTensor<B>,
) -> (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>) {
    let z = affine::<B>(xhat.clone(), gamma.clone(), beta);
    let slope = B::float_add_scalar(B::float_mul(z, one_minus::<B>(s.clone())), 1.0.into());
    let dz = B::float_mul(grad, B::float_mul(s, slope));
    layer_norm_backward::<B>(xhat, rstd, gamma, dz)
}

/// The `i`-th of three equal parts of `t`'s last dimension.
fn third<B: Backend>(t: FloatTensor<B>, i: usize) -> FloatTensor<B> {
    let shape = t.shape();
    let rank = shape.num_dims();
    let d = shape[rank - 1] / 3;
    let mut slices: Vec<Slice> = (0..rank).map(|k| Slice::from(0..shape[k])).collect();
    slices[rank - 1] = Slice::from(i * d..(i + 1) * d);
    B::float_slice(t, &slices)
}

pub fn norm_gru_train<B: Backend>(
    x: FloatTensor<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    h: FloatTensor<B>,
    eps: f64,
) -> Four<B> {
    let last = last_dim::<B>(&x);
    let (xhat, rstd) = moments::<B>(x, eps);
    let z = affine::<B>(xhat.clone(), gamma, beta);
    let r = B::sigmoid(third::<B>(z.clone(), 0));
    let c = B::float_tanh(B::float_mul(r.clone(), third::<B>(z.clone(), 1)));
    let u = B::sigmoid(B::float_sub_scalar(third::<B>(z, 2), 1.0.into()));
    let out = B::float_add(
        B::float_mul(u.clone(), c.clone()),
        B::float_mul(one_minus::<B>(u.clone()), h),
    );
    (out, xhat, rstd, B::float_cat(vec![r, c, u], last))
}

#[allow(clippy::too_many_arguments)]
pub fn norm_gru_backward<B: Backend>(
    xhat: FloatTensor<B>,
    rstd: FloatTensor<B>,
    gates: FloatTensor<B>,
    gamma: FloatTensor<B>,
    beta: FloatTensor<B>,
    h: FloatTensor<B>,
    grad: FloatTensor<B>,
) -> Four<B> {
    let last = last_dim::<B>(&xhat);
    let zc = third::<B>(affine::<B>(xhat.clone(), gamma.clone(), beta), 1);
    let (r, c, u) = (
        third::<B>(gates.clone(), 0),
        third::<B>(gates.clone(), 1),
        third::<B>(gates, 2),
    );
    let dh = B::float_mul(grad.clone(), one_minus::<B>(u.clone()));
    let du = B::float_mul(grad.clone(), B::float_sub(c.clone(), h));
    let dzu = B::float_mul(du, B::float_mul(u.clone(), one_minus::<B>(u.clone())));
    let dpre = B::float_mul(B::float_mul(grad, u), one_minus::<B>(B::float_mul(c.clone(), c)));
    let dzc = B::float_mul(dpre.clone(), r.clone());
    let dzr = B::float_mul(B::float_mul(dpre, zc), B::float_mul(r.clone(), one_minus::<B>(r)));
    let dz = B::float_cat(vec![dzr, dzc, dzu], last);
    let (dx, dgamma, dbeta) = layer_norm_backward::<B>(xhat, rstd, gamma, dz);
    (dx, dh, dgamma, dbeta)
}
