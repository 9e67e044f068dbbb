//! The networks and the world-model loss with the reference's initial
//! weights, on the first batch: encoder, RSSM (posterior and prior over
//! two sequences, one of which ends and restarts), decoder and heads, and
//! the loss terms.
//!
//! Tolerance: relative 2e-5 of the larger magnitude (or absolute near
//! zero). Each quantity passes through up to eight recurrent steps of
//! 2-layer networks with LayerNorm; f32 rounding in products summed in
//! another order (XLA's dot against burn-flex's GEMM) grows by a few ulp per
//! layer, about 1e-6 per step here; 2e-5 leaves room for that and fails on
//! any change of the computation (a missing unimix, an action or state in
//! another place, a reset not applied).

use burn::tensor::Tensor;
use delaylab::model::dist::balanced_kl;
use delaylab::model::rssm::LatentState;

use crate::golden::{Packed, assert_close, values};
use crate::weights::{Case, UNDELAYED};

const TOLERANCE: f32 = 2e-5;

/// Time-major states [T] of [B, ...] as the reference's [B, T, ...].
fn batch_major(steps: Vec<Vec<f32>>, b: usize) -> Vec<f32> {
    let t = steps.len();
    let width = steps[0].len() / b;
    let mut out = Vec::with_capacity(b * t * width);
    for i in 0..b {
        for step in &steps {
            out.extend_from_slice(&step[i * width..][..width]);
        }
    }
    out
}

struct Observed {
    case: Case,
    posts: Vec<LatentState>,
    /// The priors' probabilities, one [B, stoch, classes] per step.
    priors: Vec<Tensor<3>>,
    features: Tensor<2>,
}

fn observed() -> Observed {
    let case = Case::load();
    let agent = case.agent(UNDELAYED);
    let data = agent.sequence_batch(&case.batch(0, UNDELAYED));
    let noise = case.noise(0, UNDELAYED).observe.unwrap();
    let (posts, priors) = agent.nets.world_model.observe_with(&data, None, &noise);
    // [B T, F], batch-major.
    let b = case.setting("batch");
    let feats: Vec<Vec<f32>> = posts.iter().map(|p| values(p.features())).collect();
    let width = feats[0].len() / b;
    let flat = batch_major(feats, b);
    let n = flat.len() / width;
    let features = Tensor::from_data(burn::tensor::TensorData::new(flat, [n, width]), &case.device);
    Observed {
        case,
        posts,
        priors,
        features,
    }
}

fn first_update(case: &Case, key: &str) -> Packed {
    Packed::of(&case.golden["variants"]["undelayed"]["updates"][0][key])
}

#[test]
fn the_encoder_matches_the_reference() {
    let case = Case::load();
    let agent = case.agent(UNDELAYED);
    let batch = case.batch(0, UNDELAYED);
    let obs = Tensor::from_data(
        burn::tensor::TensorData::new(batch.obs.clone(), [batch.batch * batch.seq_len, batch.obs_dim]),
        &case.device,
    );
    let embed = agent.nets.world_model.embed(obs);
    assert_close(
        "embedding",
        &values(embed),
        &first_update(&case, "embed").values,
        TOLERANCE,
    );
}

#[test]
fn posterior_and_prior_steps_match_the_reference_across_resets() {
    let o = observed();
    let b = o.case.setting("batch");
    let of =
        |states: &[LatentState], part: fn(&LatentState) -> Vec<f32>| batch_major(states.iter().map(part).collect(), b);
    let deter = |s: &LatentState| values(s.deter.clone());
    let logit = |s: &LatentState| values(s.probs.clone().log());
    let stoch = |s: &LatentState| values(s.stoch.clone());
    // The prior's h is the posterior's: both come from the same GRU step.
    assert_close(
        "h_t",
        &of(&o.posts, deter),
        &first_update(&o.case, "post_deter").values,
        TOLERANCE,
    );
    assert_close(
        "posterior logits (with unimix)",
        &of(&o.posts, logit),
        &first_update(&o.case, "post_logit").values,
        TOLERANCE,
    );
    assert_close(
        "prior logits (with unimix)",
        &batch_major(o.priors.iter().map(|p| values(p.clone().log())).collect(), b),
        &first_update(&o.case, "prior_logit").values,
        TOLERANCE,
    );
    // The samples are one-hot from the same draws: exactly equal.
    assert_eq!(of(&o.posts, stoch), first_update(&o.case, "post_stoch").values, "z_t");
}

#[test]
fn the_decoder_and_the_heads_match_the_reference() {
    let o = observed();
    let wm = &case_agent_world_model(&o.case);
    assert_close(
        "decoded observation",
        &values(wm.decode(o.features.clone())),
        &first_update(&o.case, "decoder").values,
        TOLERANCE,
    );
    assert_close(
        "predicted reward",
        &values(wm.predict_reward(o.features.clone())),
        &first_update(&o.case, "reward_mean").values,
        TOLERANCE,
    );
    assert_close(
        "continue probability",
        &values(wm.predict_continue(o.features)),
        &first_update(&o.case, "cont_mean").values,
        TOLERANCE,
    );
}

fn case_agent_world_model(case: &Case) -> delaylab::model::world_model::WorldModel {
    case.agent(UNDELAYED).nets.world_model
}

#[test]
fn the_world_model_loss_terms_match_the_reference() {
    let o = observed();
    let b = o.case.setting("batch");
    let stack = |states: &[LatentState]| Tensor::cat(states.iter().map(|s| s.probs.clone()).collect(), 0);
    // Per step (time-major here), then as the reference's [B, T].
    let (dynamics, representation, _) = balanced_kl(stack(&o.posts), Tensor::cat(o.priors.clone(), 0), 1.0);
    let t = o.posts.len();
    let per_step = |x: Tensor<1>| {
        let v = values(x);
        batch_major(v.chunks(b).map(<[f32]>::to_vec).collect::<Vec<_>>()[..t].to_vec(), b)
    };
    let losses = &o.case.golden["variants"]["undelayed"]["updates"][0]["losses"];
    let want_dyn = Packed::of(&losses["dyn"]).values;
    // Both sides of the free bits occur in the batch.
    assert!(
        want_dyn.contains(&1.0) && want_dyn.iter().any(|&v| v > 1.0),
        "{want_dyn:?}"
    );
    assert_close("dynamics KL (free bits)", &per_step(dynamics), &want_dyn, TOLERANCE);
    assert_close(
        "representation KL (free bits)",
        &per_step(representation),
        &Packed::of(&losses["rep"]).values,
        TOLERANCE,
    );
    // The means of every term and the total, as the update computes them.
    let case = &o.case;
    let agent = case.agent(UNDELAYED);
    let data = agent.sequence_batch(&case.batch(0, UNDELAYED));
    let noise = case.noise(0, UNDELAYED).observe.unwrap();
    let (loss, _) = agent.nets.world_model.loss_with(&data, &noise);
    let mean = |name: &str| {
        let v = Packed::of(&losses[name]).values;
        v.iter().map(|&x| f64::from(x)).sum::<f64>() as f32 / v.len() as f32
    };
    let scalar = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
    for (what, ours, theirs) in [
        ("decoder loss", scalar(&loss.decoder), mean("vector")),
        ("reward loss", scalar(&loss.reward), mean("reward")),
        ("continue loss", scalar(&loss.cont), mean("cont")),
        ("dynamics loss", scalar(&loss.dynamics), mean("dyn")),
        ("representation loss", scalar(&loss.representation), mean("rep")),
    ] {
        assert_close(what, &[ours], &[theirs], TOLERANCE);
    }
    let metrics = &case.golden["variants"]["undelayed"]["updates"][0]["metrics"];
    let total = metrics["model_loss_mean"].as_f64().unwrap() as f32;
    assert_close("world-model loss", &[scalar(&loss.total)], &[total], TOLERANCE);
}

/// The paper's `small` weights do not fit a golden file: both sides set
/// them from the same formula over each parameter's reference name, shape
/// and flat index (`formula_weights` in the generator).
fn formula(key: &str, shape: &[usize]) -> Vec<f32> {
    let count: usize = shape.iter().product();
    (0..count)
        .map(|i| {
            let i = i as f64;
            let value = if key.ends_with("/kernel") {
                let fan_in = shape[0] as f64;
                (3.0 / fan_in).sqrt() * (0.618 * i + 0.1 * fan_in).sin()
            } else if key.ends_with("/norm/scale") {
                1.0 + 0.2 * (1.3 * i).sin()
            } else if key.ends_with("/initial") {
                0.5 * (0.3 * i).sin()
            } else {
                0.1 * (2.1 * i + 0.5).sin()
            };
            value as f32
        })
        .collect()
}

/// Tolerance for the small model: relative 1e-4. Its products sum 512 to
/// 1536 terms (against 32 to 64 above), through a five-layer encoder of
/// 1024 units and the GRU, so rounding differences are larger in
/// proportion.
const SMALL_TOLERANCE: f32 = 1e-4;

#[test]
fn the_papers_small_world_model_matches_the_reference_forward() {
    use delaylab::env::TaskRng;
    use delaylab::model::Preset;
    use delaylab::model::world_model::{ObserveNoise, SequenceBatch, WorldModel};
    use rand::SeedableRng;

    let golden = crate::golden::load("update.json");
    let case = &golden["small_forward"];
    let s = &case["settings"];
    let get = |name: &str| s[name].as_u64().unwrap() as usize;
    let config = Preset::Small.config();
    for (ours, name) in [
        (config.deter, "deter"),
        (config.units, "units"),
        (config.layers, "layers"),
        (config.stoch, "stoch"),
        (config.classes, "classes"),
        (config.encoder_units, "encoder_units"),
        (config.encoder_layers, "encoder_layers"),
    ] {
        assert_eq!(ours, get(name), "the small preset's {name}");
    }
    let (obs_dim, action_dim, b, t) = (get("obs_dim"), get("action_dim"), get("batch"), get("seq_len"));
    let device = burn::tensor::Device::flex();
    let model = WorldModel::new(
        &config,
        obs_dim,
        None,
        action_dim,
        &mut TaskRng::seed_from_u64(0),
        &device,
    );
    let shapes = &case["shapes"];
    let sizes = crate::weights::Sizes::of(s);
    let (model, used) = crate::weights::load(model, "world_model", sizes, UNDELAYED, &|key| {
        let shape: Vec<usize> = shapes[key]
            .as_array()?
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect();
        Some(formula(key, &shape))
    });
    assert_eq!(
        used.len(),
        shapes.as_object().unwrap().len(),
        "every reference parameter is set"
    );
    let packed = |name: &str| Packed::of(&case["batch"][name]);
    let data = SequenceBatch {
        obs: packed("vector").tensor([b, t, obs_dim], &device),
        action: packed("action").tensor([b, t, action_dim], &device),
        reward: Tensor::zeros([b, t], &device),
        is_first: packed("is_first").tensor([b, t], &device),
        is_terminal: Tensor::zeros([b, t], &device),
    };
    let uniform: Vec<Packed> = case["uniform"].as_array().unwrap().iter().map(Packed::of).collect();
    assert_eq!(uniform.len(), 2 * t);
    let stoch = get("stoch");
    let mut draws = Vec::new();
    for step in 0..t {
        for row in 0..b {
            draws.extend_from_slice(&uniform[2 * step].values[row * stoch..][..stoch]);
            draws.extend_from_slice(&uniform[2 * step + 1].values[row * stoch..][..stoch]);
        }
    }
    let noise = ObserveNoise::new(Tensor::from_data(
        burn::tensor::TensorData::new(draws, [t, b, 2 * stoch]),
        &device,
    ));
    let obs = data.obs.clone().reshape([b * t, obs_dim]);
    let want = |name: &str| Packed::of(&case[name]).values;
    assert_close(
        "small: embedding",
        &values(model.embed(obs)),
        &want("embed"),
        SMALL_TOLERANCE,
    );
    let (posts, priors) = model.observe_with(&data, None, &noise);
    let of =
        |states: &[LatentState], part: fn(&LatentState) -> Vec<f32>| batch_major(states.iter().map(part).collect(), b);
    let deter = |s: &LatentState| values(s.deter.clone());
    let logit = |s: &LatentState| values(s.probs.clone().log());
    assert_close("small: h_t", &of(&posts, deter), &want("post_deter"), SMALL_TOLERANCE);
    assert_close(
        "small: posterior logits",
        &of(&posts, logit),
        &want("post_logit"),
        SMALL_TOLERANCE,
    );
    assert_close(
        "small: prior logits",
        &batch_major(priors.iter().map(|p| values(p.clone().log())).collect(), b),
        &want("prior_logit"),
        SMALL_TOLERANCE,
    );
    let stoch_of = |s: &LatentState| values(s.stoch.clone());
    assert_eq!(of(&posts, stoch_of), want("post_stoch"), "small: z_t");
    let features = of(&posts, |s: &LatentState| values(s.features()));
    let width = features.len() / (b * t);
    let features = Tensor::from_data(burn::tensor::TensorData::new(features, [b * t, width]), &device);
    let decoded = values(model.decode(features.clone()));
    assert_close(
        "small: decoded observation",
        &decoded,
        &want("decoder"),
        SMALL_TOLERANCE,
    );
    let reward = values(model.predict_reward(features.clone()));
    assert_close(
        "small: predicted reward",
        &reward,
        &want("reward_mean"),
        SMALL_TOLERANCE,
    );
    let cont = values(model.predict_continue(features));
    assert_close(
        "small: continue probability",
        &cont,
        &want("cont_mean"),
        SMALL_TOLERANCE,
    );
}
