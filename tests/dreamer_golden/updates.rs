//! Full updates against the reference, on its weights and its draws, for
//! the undelayed agent, Extended at d = 3 (our actor built for delays up
//! to 4, so its input is padded) and Latent at d = 3: the first update's
//! imagined trajectory and scores, every update's losses, gradient norms
//! and return normalisation, and the parameters after one and three
//! updates.

use std::collections::HashMap;

use burn::tensor::Tensor;
use delaylab::agent::behavior::{Scores, score};
use delaylab::agent::{Agent, AgentNets, UpdateMetrics};
use serde_json::Value;

use crate::golden::{Packed, assert_close, assert_close_to, values};
use crate::weights::{Case, EXTENDED, LATENT, UNDELAYED, Variant, index_map, parameters, reorder_rows};

/// Losses, norms and trajectories: relative 5e-5. Imagination runs H + d
/// prior steps from posteriors that are themselves eight recurrent steps
/// deep, through the world model after one Adam step (whose parameters
/// agree to a few ulp), and the actor's and critic's gradients sum over
/// every step; f32 differences compound to about 1e-5 there.
const TOLERANCE: f32 = 5e-5;

fn reference_update(case: &Case, variant: Variant, k: usize) -> &Value {
    &case.golden["variants"][variant.name]["updates"][k]
}

/// Our time-major rows (s B + i) as the reference's batch-major ones.
fn batch_major(values: &[f32], width: usize, b: usize, t: usize) -> Vec<f32> {
    let mut out = vec![0.0; values.len()];
    for s in 0..t {
        for i in 0..b {
            out[(i * t + s) * width..][..width].copy_from_slice(&values[(s * b + i) * width..][..width]);
        }
    }
    out
}

/// The metrics both sides report, by the reference's names.
fn compare_metrics(case: &Case, variant: Variant, k: usize, ours: &UpdateMetrics) {
    let theirs = &reference_update(case, variant, k)["metrics"];
    let mut pairs = vec![
        ("model_loss_mean", ours.world_model_loss),
        ("vector_loss_mean", ours.decoder_loss),
        ("reward_loss_mean", ours.reward_loss),
        ("cont_loss_mean", ours.continue_loss),
        ("dyn_loss_mean", ours.dynamics_loss),
        ("rep_loss_mean", ours.representation_loss),
        ("post_ent_mean", ours.posterior_entropy),
        ("prior_ent_mean", ours.prior_entropy),
        ("model_opt_grad_norm", ours.world_model_grad_norm),
        ("actor_opt_loss", ours.actor_loss),
        ("actor_opt_grad_norm", ours.actor_grad_norm),
        ("extr_critic_critic_opt_loss", ours.critic_loss),
        ("extr_critic_critic_opt_grad_norm", ours.critic_grad_norm),
        ("extr_return_raw_mean", ours.imagined_return),
    ];
    // The reference's entropy metric of Extended averages over every state
    // of its shifted trajectory, the first d of which are padding; ours is
    // that of the H decisions (the entropy in the loss, compared through
    // the actor's loss and gradients).
    if variant != EXTENDED {
        pairs.push(("policy_entropy_mean", ours.actor_entropy));
    }
    for (name, value) in pairs {
        let want = theirs[name]
            .as_f64()
            .unwrap_or_else(|| panic!("{}: no metric {name}", variant.name)) as f32;
        assert_close(
            &format!("{} update {}: {name}", variant.name, k + 1),
            &[value],
            &[want],
            TOLERANCE,
        );
    }
}

/// The imagination of the first update, rebuilt from its parts: the
/// starts from the posteriors of the world model before the update, the
/// rollout with the stepped world model and the actor before the update,
/// the scores with the critic before the update.
fn compare_trajectory(case: &Case, variant: Variant, before: &AgentNets, agent: &mut Agent) {
    let batch = case.batch(0, variant);
    let noise = case.noise(0, variant);
    let data = agent.sequence_batch(&batch);
    let (_, posts) = before.world_model.loss_with(&data, noise.observe.as_ref().unwrap());
    let world_model = agent.nets.world_model.clone();
    let (imagination, first_continue) = agent.imagination(&world_model, &posts, &data, &batch, noise.roll);
    let imagined = imagination.imagine(&world_model, &before.actor, noise.imagination.as_ref().unwrap());
    let config = agent.config.clone();
    let Scores {
        rewards,
        continues,
        values: state_values,
        returns,
        weight,
        ..
    } = score(&config, &world_model, &before.critic, &imagined, first_continue);
    let traj = &reference_update(case, variant, 0)["traj"];
    let want = |key: &str| Packed::of(&traj[key]).values;
    let (b, t) = (case.setting("batch"), case.setting("seq_len"));
    let horizon = imagined.states.len() - 1;
    assert_eq!(
        horizon,
        case.setting("horizon") + if variant == EXTENDED { variant.delay } else { 0 }
    );
    let what = |name: &str| format!("{} imagination: {name}", variant.name);
    // [L + 1, N, width] in the reference's order.
    let per_state = |parts: Vec<Tensor<2>>| -> Vec<f32> {
        parts
            .into_iter()
            .flat_map(|p| {
                let width = p.dims()[1];
                batch_major(&values(p), width, b, t)
            })
            .collect()
    };
    let rows = |x: Tensor<2>| -> Vec<Tensor<2>> {
        let [steps, n] = x.dims();
        (0..steps)
            .map(|j| x.clone().slice([j..j + 1, 0..n]).reshape([n, 1]))
            .collect()
    };
    let deter = per_state(imagined.states.iter().map(|s| s.deter.clone()).collect());
    assert_close(&what("h"), &deter, &want("deter"), TOLERANCE);
    let stoch = per_state(imagined.states.iter().map(|s| s.stoch.clone()).collect());
    assert_eq!(stoch, want("stoch"), "{}: the same draws give the same z", what("z"));
    // The reference samples an action in the last state too; it executes
    // none there.
    let actions = per_state(imagined.actions.clone());
    let n_actions = actions.len();
    assert_close(&what("actions"), &actions, &want("action")[..n_actions], TOLERANCE);
    assert_eq!(per_state(rows(continues)), want("cont"), "{}", what("continues"));
    assert_close(&what("weights"), &per_state(rows(weight)), &want("weight"), TOLERANCE);
    let [steps, n] = rewards.dims();
    let after_start = rewards.slice([1..steps, 0..n]);
    assert_close(
        &what("rewards"),
        &per_state(rows(after_start)),
        &want("reward"),
        TOLERANCE,
    );
    assert_close(
        &what("lambda returns"),
        &per_state(rows(returns)),
        &want("return"),
        TOLERANCE,
    );
    let [steps, n] = state_values.dims();
    let values_before_last = state_values.slice([0..steps - 1, 0..n]);
    assert_close(
        &what("values"),
        &per_state(rows(values_before_last)),
        &want("value"),
        TOLERANCE,
    );
}

/// Each parameter's change since the start, in the reference's layout and
/// by its names (our padding rows of Extended's actor apart), with the
/// unit in the last place of each parameter's value after the change.
struct Changes {
    delta: HashMap<String, Vec<f32>>,
    ulp: HashMap<String, Vec<f32>>,
}

/// The spacing of f32 values at `x`.
fn ulp(x: f32) -> f32 {
    let x = x.abs();
    f32::from_bits(x.to_bits() + 1) - x
}

fn changes(case: &Case, variant: Variant, before: &AgentNets, after: &AgentNets) -> Changes {
    let (old, new) = (parameters(before), parameters(after));
    let mut out = Changes {
        delta: HashMap::new(),
        ulp: HashMap::new(),
    };
    for ((path, shape, a), (_, _, z)) in old.iter().zip(&new) {
        for (i, source) in index_map(path, shape, variant, case.sizes()).into_iter().enumerate() {
            let delta = z[i] - a[i];
            match source {
                Some((key, j)) => {
                    let key = key.trim_start_matches("extended:").to_string();
                    let size = case.weights[&key_of(&key, variant)].values.len();
                    let slot = out.delta.entry(key.clone()).or_insert_with(|| vec![f32::NAN; size]);
                    slot[j] = delta;
                    out.ulp.entry(key).or_insert_with(|| vec![f32::NAN; size])[j] = ulp(z[i]);
                }
                None => {
                    // Padding reads zeros: no gradient reaches its weights.
                    assert_eq!(delta, 0.0, "{path}[{i}] (padding) moved");
                }
            }
        }
    }
    out
}

fn key_of(key: &str, variant: Variant) -> String {
    if variant == EXTENDED && key == "task_behavior/ac/actor/h0/kernel" {
        format!("extended:{key}")
    } else {
        key.to_string()
    }
}

/// Parameter changes. Both sides keep parameters in f32: where the
/// computed steps agree to far better than a parameter's spacing, the two
/// stored values can still round to neighbouring f32 values, once per
/// update. So each change may differ by a few ulp of the parameter (4 ulp
/// after three updates), and a tensor's sums by the sum of those; beyond
/// that, relative 1e-3, and 2e-5 of the learning rate: Adam's step is
/// lr m / (sqrt(v) + eps), and where the moments of a parameter's
/// gradients nearly cancel (a step far below lr), their agreement of
/// about 1e-5 relative to sqrt(v) is what is left.
fn compare_changes(case: &Case, variant: Variant, k: usize, ours: &Changes) {
    let summary = reference_update(case, variant, k)["delta"]
        .as_object()
        .expect("a delta summary");
    let mut keys: Vec<&String> = summary.keys().collect();
    keys.sort();
    let mut ours_keys: Vec<&String> = ours.delta.keys().collect();
    ours_keys.sort();
    assert_eq!(keys, ours_keys, "the same parameters on both sides");
    for key in keys {
        let want = &summary[key];
        let (delta, ulps) = (&ours.delta[key], &ours.ulp[key]);
        assert!(delta.iter().all(|v| v.is_finite()), "{key}: every value is mapped");
        let what = |part: &str| format!("{} update {}: {key} {part}", variant.name, k + 1);
        let f = |name: &str| want[name].as_f64().unwrap();
        let lr = if key.starts_with("wm/") { 1e-4 } else { 3e-5 };
        let floor = 2e-5 * lr;
        let spacing: f64 = ulps.iter().map(|&u| 4.0 * f64::from(u)).sum();
        let spacing_l2: f64 = ulps.iter().map(|&u| (4.0 * f64::from(u)).powi(2)).sum::<f64>().sqrt();
        let sum: f64 = delta.iter().map(|&v| f64::from(v)).sum();
        let abs_sum: f64 = delta.iter().map(|&v| f64::from(v).abs()).sum();
        let l2: f64 = delta.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>().sqrt();
        for (part, got, theirs, slack) in [
            ("sum", sum, f("sum"), spacing + floor * delta.len() as f64),
            (
                "sum of magnitudes",
                abs_sum,
                f("abs_sum"),
                spacing + floor * delta.len() as f64,
            ),
            ("L2 norm", l2, f("l2"), spacing_l2 + floor * (delta.len() as f64).sqrt()),
        ] {
            let tolerance = slack + 1e-3 * got.abs().max(theirs.abs());
            assert!(
                (got - theirs).abs() <= tolerance,
                "{}: {got} here, {theirs} in the reference (tolerance {tolerance})",
                what(part)
            );
        }
        let at = want["at"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i.as_u64().unwrap() as usize);
        for (i, theirs) in at.zip(crate::golden::floats(&want["values"])) {
            let got = delta[i];
            let tolerance = 4.0 * ulps[i] + 1e-3 * got.abs().max(theirs.abs()) + floor as f32;
            assert!(
                (got - theirs).abs() <= tolerance,
                "{}[{i}]: {got} here, {theirs} in the reference (tolerance {tolerance})",
                what("change")
            );
        }
    }
}

fn check_variant(variant: Variant) {
    let case = Case::load();
    let mut agent = case.agent(variant);
    let start = agent.nets.clone();
    let updates = case.setting("updates");
    for k in 0..updates {
        let before = agent.nets.clone();
        let metrics = agent
            .update_with(&case.batch(k, variant), case.noise(k, variant))
            .unwrap_or_else(|e| panic!("{}: {e}", variant.name));
        compare_metrics(&case, variant, k, &metrics);
        let retnorm = &reference_update(&case, variant, k)["retnorm"];
        let (low, high) = (
            retnorm["low"].as_f64().unwrap() as f32,
            retnorm["high"].as_f64().unwrap() as f32,
        );
        let scale = &agent.return_scale;
        assert_close_to(
            &format!("{} update {}: return percentiles (EMA)", variant.name, k + 1),
            &[scale.low, scale.high],
            &[low, high],
            TOLERANCE,
            1e-3,
        );
        if k == 0 {
            compare_trajectory(&case, variant, &before, &mut agent);
        }
        if k == 0 || k + 1 == updates {
            compare_changes(&case, variant, k, &changes(&case, variant, &start, &agent.nets));
        }
    }
    // Our starts are time-major, the reference's batch-major: the mapping
    // of draws and trajectories relies on this helper.
    let rows = reorder_rows(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 1, 2, 3);
    assert_eq!(rows, [0.0, 3.0, 1.0, 4.0, 2.0, 5.0]);
    assert_eq!(batch_major(&rows, 1, 2, 3), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
}

#[test]
fn undelayed_updates_match_the_reference() {
    check_variant(UNDELAYED);
}

#[test]
fn extended_updates_match_the_reference_at_delay_3() {
    check_variant(EXTENDED);
}

#[test]
fn latent_updates_match_the_reference_at_delay_3() {
    check_variant(LATENT);
}
