//! LayerNorm fused with what follows it in DreamerV3's networks: SiLU (every
//! dense and convolutional layer) and the GRU's gates (the recurrent cell).
//!
//! Rows are normalised as burn's and the reference's LayerNorm do:
//! `xhat = (x - mean) / sqrt(var + eps)` with the biased variance, then
//! `z = gamma xhat + beta`. The training forms also write what the backward
//! pass reads (`xhat`, `1 / sqrt(var + eps)` per row, the activations), so
//! that it recomputes no exponential.
//!
//! The LayerNorm backward of a row, from the gradient `dz` of its output:
//! `dgamma += dz xhat`, `dbeta += dz`, and with `g = dz gamma`,
//! `dx = rstd (g - mean(g) - xhat mean(g xhat))`.

use std::mem::MaybeUninit;

use super::{LANES, check_output, dot, rows_of, sigmoid_of, sum_of, written};

/// The mean of a row and `1 / sqrt(var + eps)` (two passes: the variance
/// of the centred values, as burn computes it).
#[inline(always)]
fn moments(x: &[f32], eps: f32) -> (f32, f32) {
    let n = x.len() as f32;
    let mean = sum_of(x) / n;
    let mut lanes = [0.0f32; LANES];
    let chunks = x.chunks_exact(LANES);
    let tail: f32 = chunks.remainder().iter().map(|&v| (v - mean) * (v - mean)).sum();
    for chunk in chunks {
        for (s, &v) in lanes.iter_mut().zip(chunk) {
            *s += (v - mean) * (v - mean);
        }
    }
    let var = (tail + lanes.iter().sum::<f32>()) / n;
    (mean, 1.0 / (var + eps).sqrt())
}

/// `xhat` of a row into `out` (every number written); returns `rstd`.
#[inline(always)]
fn normalise(x: &[f32], eps: f32, out: &mut [MaybeUninit<f32>]) -> f32 {
    let (mean, rstd) = moments(x, eps);
    for (o, &v) in out.iter_mut().zip(x) {
        o.write((v - mean) * rstd);
    }
    rstd
}

/// The LayerNorm backward of one row: `g` holds `dz gamma` on entry and
/// `dx` on return.
#[inline(always)]
fn normalise_backward(xhat: &[f32], rstd: f32, g: &mut [f32]) {
    let n = xhat.len() as f32;
    let mean_g = sum_of(g) / n;
    let mean_gx = dot(g, xhat) / n;
    for (g, &xh) in g.iter_mut().zip(xhat) {
        *g = rstd * (*g - mean_g - xh * mean_gx);
    }
}

dispatch! {
    /// `y = silu(gamma xhat + beta)` for each row of `gamma.len()` values.
    fn norm_silu_rows(x: &[f32], gamma: &[f32], beta: &[f32], eps: f32, y: &mut [MaybeUninit<f32>]) {
        let row = gamma.len();
        rows_of(x.len(), row);
        check_output(y, x.len());
        for (x, y) in x.chunks_exact(row).zip(y.chunks_exact_mut(row)) {
            normalise(x, eps, y);
            // SAFETY: `normalise` wrote every number of the row.
            let y = unsafe { written(y) };
            for ((y, &g), &b) in y.iter_mut().zip(gamma).zip(beta) {
                let z = g * *y + b;
                *y = z * sigmoid_of(z);
            }
        }
    }
}

dispatch! {
    /// [`norm_silu_rows`], also writing `xhat`, the sigmoid `s` of each
    /// `z` and each row's `rstd`.
    fn norm_silu_train_rows(
        x: &[f32],
        gamma: &[f32],
        beta: &[f32],
        eps: f32,
        y: &mut [MaybeUninit<f32>],
        xhat: &mut [MaybeUninit<f32>],
        s: &mut [MaybeUninit<f32>],
        rstd: &mut [MaybeUninit<f32>]
    ) {
        let row = gamma.len();
        let rows = rows_of(x.len(), row);
        for out in [&*y, &*xhat, &*s] {
            check_output(out, x.len());
        }
        check_output(rstd, rows);
        let rows = x.chunks_exact(row).zip(xhat.chunks_exact_mut(row));
        let outs = y.chunks_exact_mut(row).zip(s.chunks_exact_mut(row));
        for (((x, xhat), (y, s)), r) in rows.zip(outs).zip(rstd.iter_mut()) {
            r.write(normalise(x, eps, xhat));
            // SAFETY: `normalise` wrote every number of the row.
            let xhat = unsafe { written(xhat) };
            for ((((y, s), &xh), &g), &b) in y.iter_mut().zip(s.iter_mut()).zip(xhat.iter()).zip(gamma).zip(beta) {
                let z = g * xh + b;
                let sig = sigmoid_of(z);
                s.write(sig);
                y.write(z * sig);
            }
        }
    }
}

dispatch! {
    /// The backward pass of [`norm_silu_train_rows`] for the output
    /// gradient `grad`: writes `dx`, adds to `dgamma` and `dbeta` (which
    /// therefore start initialised).
    fn norm_silu_backward_rows(
        xhat: &[f32],
        s: &[f32],
        rstd: &[f32],
        gamma: &[f32],
        beta: &[f32],
        grad: &[f32],
        dx: &mut [MaybeUninit<f32>],
        dgamma: &mut [f32],
        dbeta: &mut [f32]
    ) {
        let row = gamma.len();
        let rows = rows_of(xhat.len(), row);
        assert!(s.len() == xhat.len() && grad.len() == xhat.len() && rstd.len() == rows, "norm_silu_backward_rows: input sizes");
        check_output(dx, xhat.len());
        let ins = xhat.chunks_exact(row).zip(s.chunks_exact(row)).zip(grad.chunks_exact(row));
        for (((xhat, s), grad), (dx, &r)) in ins.zip(dx.chunks_exact_mut(row).zip(rstd)) {
            let params = gamma.iter().zip(beta);
            let sums = dgamma.iter_mut().zip(dbeta.iter_mut());
            for (((((d, &xh), &s), &gr), (&g, &b)), (dg, db)) in dx.iter_mut().zip(xhat).zip(s).zip(grad).zip(params).zip(sums) {
                let z = g * xh + b;
                let dz = gr * s * (1.0 + z * (1.0 - s));
                *dg += dz * xh;
                *db += dz;
                d.write(dz * g);
            }
            // SAFETY: the loop above wrote every number of the row.
            normalise_backward(xhat, r, unsafe { written(dx) });
        }
    }
}

/// One GRU step from a row's normalised gates `z = [reset, candidate,
/// update]` (D each) and the state `h`: `r = sigmoid(z_r)`,
/// `c = tanh(r z_c)`, `u = sigmoid(z_u - 1)`, `h' = u c + (1 - u) h`.
/// Writes every number of `h'`, and of `r, c, u` into `gates` when it is
/// not empty.
#[inline(always)]
fn gru_gates(z: &[f32], h: &[f32], out: &mut [MaybeUninit<f32>], gates: &mut [MaybeUninit<f32>]) {
    let d = h.len();
    let (zr, rest) = z.split_at(d);
    let (zc, zu) = rest.split_at(d);
    if gates.is_empty() {
        for ((((o, &zr), &zc), &zu), &h) in out.iter_mut().zip(zr).zip(zc).zip(zu).zip(h) {
            let r = sigmoid_of(zr);
            let c = tanh_of(r * zc);
            let u = sigmoid_of(zu - 1.0);
            o.write(u * c + (1.0 - u) * h);
        }
        return;
    }
    let (gr, rest) = gates.split_at_mut(d);
    let (gc, gu) = rest.split_at_mut(d);
    let saved = gr.iter_mut().zip(gc.iter_mut()).zip(gu.iter_mut());
    for (((((o, &zr), &zc), &zu), &h), ((gr, gc), gu)) in out.iter_mut().zip(zr).zip(zc).zip(zu).zip(h).zip(saved) {
        let r = sigmoid_of(zr);
        let c = tanh_of(r * zc);
        let u = sigmoid_of(zu - 1.0);
        gr.write(r);
        gc.write(c);
        gu.write(u);
        o.write(u * c + (1.0 - u) * h);
    }
}

/// The rows of gates `[3D]` and states `[D]`; panics unless whole rows
/// of each, as many of one as of the other.
#[inline(always)]
fn gru_rows(gates: usize, row: usize, states: usize) -> usize {
    assert!(row.is_multiple_of(3), "GRU gates of {row} numbers: not three parts");
    let rows = rows_of(gates, row);
    assert_eq!(
        states,
        rows * (row / 3),
        "{rows} rows of gates but {states} state numbers"
    );
    rows
}

#[inline(always)]
fn tanh_of(x: f32) -> f32 {
    1.0 - 2.0 / (super::exp(2.0 * x) + 1.0)
}

dispatch! {
    /// The GRU step after LayerNorm for rows of gates `x` [3D] (before
    /// normalisation) and states `h` [D]: `out = h'` (see `gru_gates`).
    fn norm_gru_rows(x: &[f32], gamma: &[f32], beta: &[f32], eps: f32, h: &[f32], out: &mut [MaybeUninit<f32>]) {
        let row = gamma.len();
        let d = row / 3;
        let rows = gru_rows(x.len(), row, h.len());
        check_output(out, rows * d);
        let mut z = vec![MaybeUninit::uninit(); row];
        for ((x, h), out) in x.chunks_exact(row).zip(h.chunks_exact(d)).zip(out.chunks_exact_mut(d)) {
            normalise(x, eps, &mut z);
            // SAFETY: `normalise` wrote every number of the row.
            let z = unsafe { written(&mut z) };
            for ((z, &g), &b) in z.iter_mut().zip(gamma).zip(beta) {
                *z = g * *z + b;
            }
            gru_gates(z, h, out, &mut []);
        }
    }
}

dispatch! {
    /// [`norm_gru_rows`], also writing `xhat` [3D], each row's `rstd` and
    /// the gates `r, c, u` [3D].
    fn norm_gru_train_rows(
        x: &[f32],
        gamma: &[f32],
        beta: &[f32],
        eps: f32,
        h: &[f32],
        out: &mut [MaybeUninit<f32>],
        xhat: &mut [MaybeUninit<f32>],
        rstd: &mut [MaybeUninit<f32>],
        gates: &mut [MaybeUninit<f32>]
    ) {
        let row = gamma.len();
        let d = row / 3;
        let rows = gru_rows(x.len(), row, h.len());
        check_output(out, rows * d);
        check_output(xhat, x.len());
        check_output(rstd, rows);
        check_output(gates, x.len());
        let mut z = vec![0.0f32; row];
        let ins = x.chunks_exact(row).zip(h.chunks_exact(d));
        let outs = out.chunks_exact_mut(d).zip(xhat.chunks_exact_mut(row)).zip(gates.chunks_exact_mut(row));
        for (((x, h), ((out, xhat), gates)), r) in ins.zip(outs).zip(rstd.iter_mut()) {
            r.write(normalise(x, eps, xhat));
            // SAFETY: `normalise` wrote every number of the row.
            let xhat = unsafe { written(xhat) };
            for (((z, &xh), &g), &b) in z.iter_mut().zip(xhat.iter()).zip(gamma).zip(beta) {
                *z = g * xh + b;
            }
            gru_gates(&z, h, out, gates);
        }
    }
}

dispatch! {
    /// The backward pass of [`norm_gru_train_rows`] for the gradient
    /// `grad` [D] of `h'`: writes `dx` [3D] and `dh` [D], adds to `dgamma`
    /// and `dbeta` [3D] (which therefore start initialised).
    fn norm_gru_backward_rows(
        xhat: &[f32],
        rstd: &[f32],
        gates: &[f32],
        gamma: &[f32],
        beta: &[f32],
        h: &[f32],
        grad: &[f32],
        dx: &mut [MaybeUninit<f32>],
        dh: &mut [MaybeUninit<f32>],
        dgamma: &mut [f32],
        dbeta: &mut [f32]
    ) {
        let row = gamma.len();
        let d = row / 3;
        let rows = gru_rows(xhat.len(), row, h.len());
        assert!(gates.len() == xhat.len() && grad.len() == h.len() && rstd.len() == rows, "norm_gru_backward_rows: input sizes");
        check_output(dx, xhat.len());
        check_output(dh, h.len());
        let ins = xhat.chunks_exact(row).zip(gates.chunks_exact(row)).zip(h.chunks_exact(d)).zip(grad.chunks_exact(d));
        let outs = dx.chunks_exact_mut(row).zip(dh.chunks_exact_mut(d)).zip(rstd);
        for ((((xhat, gates), h), grad), ((dx, dh), &r)) in ins.zip(outs) {
            let (rs, rest) = gates.split_at(d);
            let (cs, us) = rest.split_at(d);
            let (dzr, rest) = dx.split_at_mut(d);
            let (dzc, dzu) = rest.split_at_mut(d);
            // z_c, which the candidate's gradient needs, from xhat.
            let (xc, gc, bc) = (&xhat[d..2 * d], &gamma[d..2 * d], &beta[d..2 * d]);
            let cand = xc.iter().zip(gc).zip(bc);
            let gate_values = rs.iter().zip(cs).zip(us);
            let grads = dzr.iter_mut().zip(dzc.iter_mut()).zip(dzu.iter_mut()).zip(dh.iter_mut());
            for ((((g, &h), ((&r, &c), &u)), ((&xh, &gm), &bt)), (((dzr, dzc), dzu), dh)) in
                grad.iter().zip(h).zip(gate_values).zip(cand).zip(grads)
            {
                let zc = gm * xh + bt;
                let dc = g * u;
                dh.write(g * (1.0 - u));
                dzu.write(g * (c - h) * u * (1.0 - u));
                let dpre = dc * (1.0 - c * c);
                dzc.write(dpre * r);
                dzr.write(dpre * zc * r * (1.0 - r));
            }
            // SAFETY: the loop above wrote the row's three parts, each of d numbers.
            let dx = unsafe { written(dx) };
            // dz -> dgamma, dbeta, then dz gamma -> dx.
            let params = gamma.iter().zip(dgamma.iter_mut()).zip(dbeta.iter_mut());
            for ((d, &xh), ((&g, dg), db)) in dx.iter_mut().zip(xhat).zip(params) {
                *dg += *d * xh;
                *db += *d;
                *d *= g;
            }
            normalise_backward(xhat, r, dx);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::buffers::{nans, read};
    use super::*;

    /// LayerNorm of a row in f64, the plain way.
    fn layer_norm(x: &[f32], gamma: &[f32], beta: &[f32], eps: f64) -> Vec<f64> {
        let n = x.len() as f64;
        let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        x.iter()
            .zip(gamma)
            .zip(beta)
            .map(|((&v, &g), &b)| (v as f64 - mean) / (var + eps).sqrt() * g as f64 + b as f64)
            .collect()
    }

    fn sig(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    fn values(n: usize, scale: f32, shift: f32) -> Vec<f32> {
        (0..n).map(|i| ((i as f32 * 0.37 + shift).sin()) * scale).collect()
    }

    /// The loss sum(w y) of the f64 LayerNorm-SiLU, for finite differences.
    fn norm_silu_loss(x: &[f32], gamma: &[f32], beta: &[f32], w: &[f32]) -> f64 {
        let row = gamma.len();
        x.chunks(row)
            .zip(w.chunks(row))
            .map(|(x, w)| {
                let z = layer_norm(x, gamma, beta, 1e-3);
                z.iter().zip(w).map(|(&z, &w)| z * sig(z) * w as f64).sum::<f64>()
            })
            .sum()
    }

    #[test]
    fn norm_silu_matches_the_plain_formula_values_and_gradients() {
        // Rows of 37: whole 16-lane chunks and a tail.
        let (rows, row) = (3, 37);
        let x = values(rows * row, 2.0, 0.1);
        let gamma = values(row, 0.5, 1.3).iter().map(|g| g + 1.0).collect::<Vec<_>>();
        let beta = values(row, 0.3, 2.1);
        let w = values(rows * row, 1.0, 0.7);
        let mut y = nans(rows * row);
        norm_silu_rows(&x, &gamma, &beta, 1e-3, &mut y);
        let y = read(&y);
        let (mut y2, mut xhat, mut s, mut rstd) = (nans(rows * row), nans(rows * row), nans(rows * row), nans(rows));
        norm_silu_train_rows(&x, &gamma, &beta, 1e-3, &mut y2, &mut xhat, &mut s, &mut rstd);
        let (y2, xhat, s, rstd) = (read(&y2), read(&xhat), read(&s), read(&rstd));
        assert_eq!(y, y2);
        assert!(
            xhat.iter().chain(&s).chain(&rstd).all(|v| v.is_finite()),
            "an unwritten number"
        );
        for (xr, yr) in x.chunks(row).zip(y.chunks(row)) {
            for (z, &y) in layer_norm(xr, &gamma, &beta, 1e-3).iter().zip(yr) {
                assert!((z * sig(*z) - y as f64).abs() < 1e-5, "{} vs {y}", z * sig(*z));
            }
        }
        let (mut dx, mut dgamma, mut dbeta) = (nans(rows * row), vec![0.0; row], vec![0.0; row]);
        norm_silu_backward_rows(&xhat, &s, &rstd, &gamma, &beta, &w, &mut dx, &mut dgamma, &mut dbeta);
        let dx = read(&dx);
        assert!(dx.iter().all(|v| v.is_finite()), "an unwritten gradient");
        let h = 1e-3;
        let numeric = |f: &dyn Fn(f32) -> f64| (f(h) - f(-h)) / (2.0 * h as f64);
        for i in [0, 5, 36, 40, 110] {
            let d = numeric(&|e| {
                let mut x = x.clone();
                x[i] += e;
                norm_silu_loss(&x, &gamma, &beta, &w)
            });
            assert!(
                (d - dx[i] as f64).abs() < 2e-3 * d.abs().max(1.0),
                "dx[{i}]: {d} vs {}",
                dx[i]
            );
        }
        for i in [0, 17, 36] {
            let dg = numeric(&|e| {
                let mut g = gamma.clone();
                g[i] += e;
                norm_silu_loss(&x, &g, &beta, &w)
            });
            let db = numeric(&|e| {
                let mut b = beta.clone();
                b[i] += e;
                norm_silu_loss(&x, &gamma, &b, &w)
            });
            assert!(
                (dg - dgamma[i] as f64).abs() < 2e-3 * dg.abs().max(1.0),
                "dgamma[{i}]: {dg} vs {}",
                dgamma[i]
            );
            assert!(
                (db - dbeta[i] as f64).abs() < 2e-3 * db.abs().max(1.0),
                "dbeta[{i}]: {db} vs {}",
                dbeta[i]
            );
        }
    }

    /// The loss sum(w h') of the f64 LayerNorm-GRU step.
    fn gru_loss(x: &[f32], gamma: &[f32], beta: &[f32], h: &[f32], w: &[f32]) -> f64 {
        let (row, d) = (gamma.len(), gamma.len() / 3);
        let mut total = 0.0;
        for ((x, h), w) in x.chunks(row).zip(h.chunks(d)).zip(w.chunks(d)) {
            let z = layer_norm(x, gamma, beta, 1e-3);
            for i in 0..d {
                let r = sig(z[i]);
                let c = (r * z[d + i]).tanh();
                let u = sig(z[2 * d + i] - 1.0);
                total += (u * c + (1.0 - u) * h[i] as f64) * w[i] as f64;
            }
        }
        total
    }

    #[test]
    fn norm_gru_matches_the_plain_formula_values_and_gradients() {
        let (rows, d) = (2, 19);
        let row = 3 * d;
        let x = values(rows * row, 1.5, 0.2);
        let gamma = values(row, 0.4, 0.9).iter().map(|g| g + 1.0).collect::<Vec<_>>();
        let beta = values(row, 0.2, 1.7);
        let h = values(rows * d, 0.8, 3.1);
        let w = values(rows * d, 1.0, 0.4);
        let mut out = nans(rows * d);
        norm_gru_rows(&x, &gamma, &beta, 1e-3, &h, &mut out);
        let out = read(&out);
        let (mut out2, mut xhat, mut rstd, mut gates) =
            (nans(rows * d), nans(rows * row), nans(rows), nans(rows * row));
        norm_gru_train_rows(&x, &gamma, &beta, 1e-3, &h, &mut out2, &mut xhat, &mut rstd, &mut gates);
        let (out2, xhat, rstd, gates) = (read(&out2), read(&xhat), read(&rstd), read(&gates));
        assert_eq!(out, out2);
        assert!(
            xhat.iter().chain(&rstd).chain(&gates).all(|v| v.is_finite()),
            "an unwritten number"
        );
        // Each output against the formula: the loss with one weight set.
        for i in [0, 7, 18, 19, 37] {
            let mut one = vec![0.0; rows * d];
            one[i] = 1.0;
            let want = gru_loss(&x, &gamma, &beta, &h, &one);
            assert!((want - out[i] as f64).abs() < 1e-5, "h'[{i}]: {want} vs {}", out[i]);
        }
        let (mut dx, mut dh, mut dgamma, mut dbeta) =
            (nans(rows * row), nans(rows * d), vec![0.0; row], vec![0.0; row]);
        norm_gru_backward_rows(
            &xhat,
            &rstd,
            &gates,
            &gamma,
            &beta,
            &h,
            &w,
            &mut dx,
            &mut dh,
            &mut dgamma,
            &mut dbeta,
        );
        let (dx, dh) = (read(&dx), read(&dh));
        assert!(dx.iter().chain(&dh).all(|v| v.is_finite()), "an unwritten gradient");
        let e = 1e-3;
        let numeric = |f: &dyn Fn(f32) -> f64| (f(e) - f(-e)) / (2.0 * e as f64);
        let close = |a: f64, b: f32| (a - b as f64).abs() < 2e-3 * a.abs().max(1.0);
        for i in [0, 10, 20, 30, 40, 56, 57, 100] {
            let d_num = numeric(&|t| {
                let mut x = x.clone();
                x[i] += t;
                gru_loss(&x, &gamma, &beta, &h, &w)
            });
            assert!(close(d_num, dx[i]), "dx[{i}]: {d_num} vs {}", dx[i]);
        }
        for i in [0, 18, 25] {
            let d_num = numeric(&|t| {
                let mut h = h.clone();
                h[i] += t;
                gru_loss(&x, &gamma, &beta, &h, &w)
            });
            assert!(close(d_num, dh[i]), "dh[{i}]: {d_num} vs {}", dh[i]);
        }
        for i in [1, 22, 50] {
            let dg = numeric(&|t| {
                let mut g = gamma.clone();
                g[i] += t;
                gru_loss(&x, &g, &beta, &h, &w)
            });
            let db = numeric(&|t| {
                let mut b = beta.clone();
                b[i] += t;
                gru_loss(&x, &gamma, &b, &h, &w)
            });
            assert!(close(dg, dgamma[i]), "dgamma[{i}]: {dg} vs {}", dgamma[i]);
            assert!(close(db, dbeta[i]), "dbeta[{i}]: {db} vs {}", dbeta[i]);
        }
    }
}
