//! What has changed in a scenario since one of its runs was trained. A
//! checkpoint's `meta.ron` holds the run's whole configuration (task,
//! strategy, delays, observability, seed, the resolved model or baseline,
//! the train and eval settings), which is its fingerprint: `study`
//! compares it with what the scenario file says now, so that a run trained
//! under an older budget or model is not counted as a run of the new one.

use serde::Serialize;
use serde_json::Value;

use crate::checkpoint::CheckpointMeta;
use crate::scenario::{Job, Run};

/// Every setting of `run` (as the scenario file says now) that differs from
/// what its checkpoint `meta` was trained with, one `field: old -> new`
/// each; empty when the run is the one trained (or is not a training run).
pub fn config_changes(run: &Run, meta: &CheckpointMeta) -> Vec<String> {
    let Job::Train(job) = &run.job else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut compare = |field: &str, old: Value, new: Value| diff(field, &old, &new, &mut out);
    compare("task", json(&meta.task), json(&job.task));
    compare("strategy", json(meta.strategy.name()), json(job.strategy.name()));
    compare("train_delay", json(&meta.train_delay), json(&job.train_delay));
    compare("delay", json(&meta.eval_delay), json(&run.delay));
    compare("observability", json(&meta.observability), json(&run.observability));
    compare("seed", json(meta.seed), json(run.seed));
    if job.strategy.has_world_model() {
        compare("model", json(&meta.model), json(job.model.resolve()));
    } else {
        compare("baseline", json(&meta.baseline), json(&job.baseline.config));
    }
    compare("train", json(&meta.train), json(&job.train));
    compare("eval", json(&meta.eval), json(&run.eval));
    out
}

fn json(value: impl Serialize) -> Value {
    serde_json::to_value(value).unwrap_or(Value::Null)
}

/// The differences between `old` and `new` under `field`, object fields
/// one by one.
fn diff(field: &str, old: &Value, new: &Value, out: &mut Vec<String>) {
    match (old, new) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            for key in keys {
                let (x, y) = (a.get(key).unwrap_or(&Value::Null), b.get(key).unwrap_or(&Value::Null));
                diff(&format!("{field}.{key}"), x, y, out);
            }
        }
        (a, b) if a != b => out.push(format!("{field}: {a} -> {b}")),
        _ => {}
    }
}

/// The settings two finished runs of one study differ in beyond the grid's
/// axes (task, strategy, delays, observability, seed): the model or the
/// baseline, the train and eval settings, one `field: a -> b` each. Runs
/// that differ so are not comparable cells of one table.
pub fn settings_differences(a: &CheckpointMeta, b: &CheckpointMeta) -> Vec<String> {
    let mut out = Vec::new();
    let mut compare = |field: &str, old: Value, new: Value| diff(field, &old, &new, &mut out);
    if a.strategy.has_world_model() == b.strategy.has_world_model() {
        if a.strategy.has_world_model() {
            compare("model", json(&a.model), json(&b.model));
        } else {
            compare("baseline", json(&a.baseline), json(&b.baseline));
        }
    }
    compare("train", json(&a.train), json(&b.train));
    compare("eval", json(&a.eval), json(&b.eval));
    // The largest delay the agent is built for follows the grid's delays.
    out.retain(|d| !d.starts_with("train.max_delay"));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_fields_are_named_one_by_one() {
        let mut out = Vec::new();
        let old = serde_json::json!({"deter": 32, "units": 64, "name": "tiny"});
        let new = serde_json::json!({"deter": 64, "units": 64, "name": "tiny"});
        diff("model", &old, &new, &mut out);
        assert_eq!(out, ["model.deter: 32 -> 64"]);
    }
}
