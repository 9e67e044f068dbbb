//! The reference's functions on their own inputs (`functions.json`).
//!
//! Tolerances: both sides compute in f32. Element-wise transforms agree to
//! a few ulp (relative 1e-6); a two-hot log-likelihood or mean sums 255
//! terms in another order and bins from another `linspace` (relative 1e-5);
//! the return normaliser folds exact percentiles of the same inputs into an
//! EMA (relative 1e-6); a KL sums 20 log-ratios (relative 1e-5).

use burn::tensor::{Device, Tensor, TensorData};
use delaylab::model::dist::{
    ReturnScale, TwoHot, balanced_kl, lambda_returns, symexp, symexp_f32, symlog, symlog_f32, unimix_probs,
};
use serde_json::Value;

use crate::golden::{assert_close, floats, tensor1, values};

fn golden() -> Value {
    crate::golden::load("functions.json")
}

#[test]
fn symlog_and_symexp_match_the_reference() {
    let g = golden();
    let case = &g["symlog"];
    let (x, y) = (floats(&case["x"]), floats(&case["y"]));
    let want_log = floats(&case["symlog"]);
    let want_exp = floats(&case["symexp"]);
    assert_close("symlog", &values(symlog(tensor1(&x))), &want_log, 1e-6);
    assert_close("symexp", &values(symexp(tensor1(&y))), &want_exp, 1e-6);
    let scalar_log: Vec<f32> = x.iter().map(|&v| symlog_f32(v)).collect();
    let scalar_exp: Vec<f32> = y.iter().map(|&v| symexp_f32(v)).collect();
    assert_close("symlog_f32", &scalar_log, &want_log, 1e-6);
    assert_close("symexp_f32", &scalar_exp, &want_exp, 1e-6);
}

#[test]
fn two_hot_heads_match_the_reference_inside_on_and_beyond_the_bins() {
    let g = golden();
    let case = &g["two_hot"];
    let bins = case["bins"].as_u64().unwrap() as usize;
    let (low, high) = (
        case["low"].as_f64().unwrap() as f32,
        case["high"].as_f64().unwrap() as f32,
    );
    let two_hot = TwoHot::new(bins, low, high);
    let rows: Vec<Vec<f32>> = case["logits"].as_array().unwrap().iter().map(floats).collect();
    let n = rows.len();
    let logits = Tensor::<2>::from_data(TensorData::new(rows.concat(), [n, bins]), &Device::flex());
    let targets = floats(&case["targets"]);
    assert_close(
        "log_prob",
        &values(two_hot.log_prob(logits.clone(), tensor1(&targets))),
        &floats(&case["log_prob"]),
        1e-5,
    );
    assert_close("mean", &values(two_hot.mean(logits)), &floats(&case["mean"]), 1e-5);
}

#[test]
fn the_return_scale_follows_the_reference_normaliser() {
    let g = golden();
    let case = &g["return_scale"];
    let settings = &case["settings"];
    assert_eq!(settings["impl"], "perc_ema");
    assert_eq!(
        (settings["perclo"].as_f64(), settings["perchi"].as_f64()),
        (Some(5.0), Some(95.0))
    );
    // The reference divides by max(1 / max, high - low) with max = 1: the
    // same floor of 1 as ours. Its offset (the low EMA) cancels in the
    // advantage, (ret - offset) / s - (value - offset) / s.
    assert_eq!(settings["max"].as_f64(), Some(1.0));
    let mut scale = ReturnScale {
        decay: settings["decay"].as_f64().unwrap(),
        ..ReturnScale::default()
    };
    let (mut lows, mut divisors) = (Vec::new(), Vec::new());
    for batch in case["batches"].as_array().unwrap() {
        divisors.push(scale.update(&floats(batch)));
        lows.push(scale.low);
    }
    assert_close("offset (low EMA)", &lows, &floats(&case["offset"]), 1e-6);
    assert_close("invscale (divisor)", &divisors, &floats(&case["invscale"]), 1e-6);
}

/// x W + b for rows `x` [N][in] and a layer as the reference exported it
/// (kernel [in][out], bias [out]).
fn linear(x: &Value, layer: &Value) -> Vec<f32> {
    let kernel: Vec<Vec<f32>> = layer["kernel"].as_array().unwrap().iter().map(floats).collect();
    let bias = floats(&layer["bias"]);
    let mut out = Vec::new();
    for row in x.as_array().unwrap().iter().map(floats) {
        for (j, b) in bias.iter().enumerate() {
            out.push(b + row.iter().zip(&kernel).map(|(v, k)| v * k[j]).sum::<f32>());
        }
    }
    out
}

#[test]
fn unimix_latents_and_the_kl_losses_with_free_bits_match_the_reference() {
    let g = golden();
    let case = &g["kl"];
    let settings = &case["settings"];
    let (stoch, classes) = (
        settings["stoch"].as_u64().unwrap() as usize,
        settings["classes"].as_u64().unwrap() as usize,
    );
    let (unimix, free) = (settings["unimix"].as_f64().unwrap(), settings["free"].as_f64().unwrap());
    let probs = |x: &str, layer: &str| {
        let logits = linear(&case[x], &case[layer]);
        let n = logits.len() / (stoch * classes);
        unimix_probs(
            Tensor::<3>::from_data(TensorData::new(logits, [n, stoch, classes]), &Device::flex()),
            unimix,
        )
    };
    let (post, prior) = (probs("x_post", "post_layer"), probs("x_prior", "prior_layer"));
    let logit = |p: &Tensor<3>| p.clone().log().into_data().try_to_vec::<f32>().unwrap();
    // The reference keeps log(unimix probabilities) as the latents' logits.
    assert_close("posterior logits", &logit(&post), &floats(&case["post_logit"]), 1e-5);
    assert_close("prior logits", &logit(&prior), &floats(&case["prior_logit"]), 1e-5);
    let (dynamics, representation, _) = balanced_kl(post, prior, free);
    let (want_dyn, want_rep) = (floats(&case["dyn_loss"]), floats(&case["rep_loss"]));
    // Some rows lie below the free bits, some above: the clamp is per row.
    assert!(want_dyn.contains(&(free as f32)) && want_dyn.iter().any(|&v| v > free as f32 + 0.5));
    assert_close("dynamics loss", &values(dynamics), &want_dyn, 1e-5);
    assert_close("representation loss", &values(representation), &want_rep, 1e-5);
}

#[test]
fn lambda_returns_match_the_reference() {
    let g = golden();
    let case = &g["lambda_returns"];
    let settings = &case["settings"];
    let rows = |key: &str| -> Vec<Vec<f32>> { case[key].as_array().unwrap().iter().map(floats).collect() };
    let (reward, cont, value, want) = (rows("reward"), rows("cont"), rows("value"), rows("return"));
    let (steps, batch) = (reward.len(), reward[0].len());
    let tensor2 = |rows: &[Vec<f32>]| {
        Tensor::<2>::from_data(TensorData::new(rows.concat(), [rows.len(), batch]), &Device::flex())
    };
    // The reference's discount is 1 - 1 / horizon, as the presets' gamma;
    // cont[t] belongs to state t, and a reward to the step into state t + 1.
    let gamma = 1.0 - 1.0 / settings["horizon"].as_f64().unwrap();
    assert_eq!(gamma, delaylab::model::Preset::Small.config().gamma);
    let lambda = settings["return_lambda"].as_f64().unwrap();
    assert_eq!(lambda, delaylab::model::Preset::Small.config().lambda);
    let got = lambda_returns(tensor2(&reward), tensor2(&cont[1..]), tensor2(&value), gamma, lambda);
    assert_eq!(got.dims(), [steps, batch]);
    let got = got.into_data().try_to_vec::<f32>().unwrap();
    assert_close("lambda returns", &got, &want.concat(), 1e-5);
}
