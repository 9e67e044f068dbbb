//! Annotated templates: what `delaylab scenario new KIND` prints. Every
//! field is shown with its default (the model's from the field list of
//! `model::config`); each template passes `delaylab scenario check` as it
//! is.

use super::ScenarioKind;
use crate::model::baseline::BASELINE_FIELDS;
use crate::model::config::FieldSpec;
use crate::model::{BaselineConfig, MODEL_FIELDS, Preset};

/// The annotated template of a kind of scenario.
pub fn template(kind: ScenarioKind) -> String {
    let text = match kind {
        ScenarioKind::Train => TRAIN,
        ScenarioKind::Eval => EVAL,
        ScenarioKind::Study => STUDY,
    };
    let small = Preset::Small.config();
    let sac = BaselineConfig::default();
    text.replace(
        "MODEL_DEFAULTS\n",
        &field_defaults(MODEL_FIELDS, |f| small.field_text(f), "        "),
    )
    .replace("BASELINE_SECTION\n", BASELINE_SECTION)
    .replace(
        "BASELINE_DEFAULTS\n",
        &field_defaults(BASELINE_FIELDS, |f| sac.field_text(f), "        "),
    )
    .replace("TRAIN_SECTION\n", TRAIN_SECTION)
    .replace("EVAL_SECTION\n", EVAL_SECTION)
}

/// The baselines' section of the Train and Study templates.
const BASELINE_SECTION: &str = r#"    // The model-free baselines' hyperparameters (Sac, SacAugmented, DcAc;
    // the world-model strategies ignore them). Their batch is `batch` here,
    // else train.batch (SAC: 256), and their train_ratio counts transitions
    // (256 with batch 256: one update per step).
    baseline: (
        // "sac": Haarnoja et al. (2018), appendix table 1; "dcac": the same
        // with alpha fixed at 0.2 (Bouteiller et al.'s code).
        preset: "sac",
BASELINE_DEFAULTS
    ),
"#;

/// The training section of the Train and Study templates, up to the line
/// on `max_delay`, which differs.
const TRAIN_SECTION: &str = r#"    train: (
        // Agent steps; each is `action_repeat` control steps (frames).
        env_steps: 500_000,
        // Replayed steps per agent step (DreamerV3: 512).
        train_ratio: 512,
        envs: 4,
        batch: 16,
        seq_len: 64,
        // Random-action steps before the first update.
        prefill: 2_500,
        // Default: 2 for dmc/ tasks, 1 otherwise.
        // action_repeat: 1,
        // Agent steps between checkpoints; 0: only at the end.
        checkpoint_every: 50_000,
"#;

/// The evaluation section of the Train and Study templates.
const EVAL_SECTION: &str = r#"    eval: (
        episodes: 10,
        // Agent steps between evaluations; 0: only at the end.
        every: 10_000,
        // Sample (as the paper's code) or Mean.
        mode: Sample,
    ),
"#;

/// The widest line of a template.
const WIDTH: usize = 80;

/// Every field of `fields` with its default value (`text` of its name;
/// or what it means when unset), as comment lines indented by `indent`.
fn field_defaults(fields: &[FieldSpec], text: impl Fn(&str) -> Option<String>, indent: &str) -> String {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for field in fields {
        let item = match text(field.name) {
            Some(value) => format!("{}: {value},", field.name),
            None => format!("{} (default: {}),", field.name, field.unset.unwrap_or("unset")),
        };
        if !line.is_empty() && indent.len() + "// ".len() + line.len() + 1 + item.len() > WIDTH {
            lines.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(&item);
    }
    lines.push(line);
    lines.iter().map(|l| format!("{indent}// {l}\n")).collect()
}

const STUDY: &str = r#"// A delaylab study: a grid of training runs, tasks x strategies x delays x
// observability x seeds, numbered in that order (seeds vary fastest).
// Only `tasks` and `delays` are required; every other field is shown with
// its default. Check it with `delaylab scenario check FILE`; the format is
// described in delaylab-scenario(5).
Study(
    // Names the output folder (default: the file name without `.ron`).
    name: "my-study",
    // Task names as `delaylab env list` prints them.
    tasks: ["gym/HalfCheetah-v4"],
    // Extended, Memoryless, Latent, Agnostic (default: these four), and the
    // model-free baselines Sac, SacAugmented and DcAc. Agnostic trains
    // without delay and is evaluated at the grid's delay.
    strategies: [Extended, Memoryless, Latent, Agnostic],
    // Observation delays in agent steps, at most 1000: Constant(D),
    // Uniform(min: A, max: B), Weighted([(D, WEIGHT), ...]) or
    // Histogram("FILE") (`delay count` lines; relative to this file's folder).
    delays: [Constant(2), Constant(5), Constant(10), Constant(20)],
    // Full, or VelocityMask(rho: R): remove a fraction R of the velocity
    // components (optional: mode: Drop or Zero, seed: S choosing which).
    observability: [Full],
    seeds: [0],
    // Proprio (the task's vector) or Pixels(size: 64) (dmc/ tasks only;
    // quality: Fast, the default, or Full: dm_control's shadows and multisampling).
    obs: Proprio,
    model: (
        // "tiny", "small", "medium" or "large" (DreamerV3's small, medium,
        // large; tiny is for CPUs). Any size below overrides the preset.
        preset: "small",
MODEL_DEFAULTS
    ),
BASELINE_SECTION
TRAIN_SECTION
        // The largest delay Extended's actor takes pending actions for;
        // default: each run's largest delay.
        // max_delay: 20,
    ),
EVAL_SECTION
    // Runs write to OUT_DIR/NAME/INDEX-...; relative to the current directory.
    out_dir: "runs",
)
"#;

const TRAIN: &str = r#"// One delaylab training run. Only `task` is required; every other field
// is shown with its default. Check it with `delaylab scenario check FILE`;
// the format is described in delaylab-scenario(5).
Train(
    // Names the output folder (default: the file name without `.ron`).
    name: "my-run",
    // A task name as `delaylab env list` prints it.
    task: "toy/pendulum",
    // Extended, Memoryless, Latent or Agnostic (trains without delay and is
    // evaluated at `delay`), or a model-free baseline: Sac (the delivered
    // observation alone), SacAugmented (with the pending actions) or DcAc
    // (the delay-correcting actor-critic; needs a delay of at least 1).
    strategy: Extended,
    // In agent steps, at most 1000: Constant(D), Uniform(min: A, max: B),
    // Weighted([(D, WEIGHT), ...]) or Histogram("FILE") (relative to this
    // file's folder).
    delay: Constant(0),
    // Full, or VelocityMask(rho: R) (optional: mode: Drop or Zero, seed: S).
    observability: Full,
    seed: 0,
    // Proprio (the task's vector) or Pixels(size: 64) (dmc/ tasks only;
    // quality: Fast, the default, or Full: dm_control's shadows and multisampling).
    obs: Proprio,
    model: (
        // "tiny", "small", "medium" or "large"; any size below overrides it.
        preset: "small",
MODEL_DEFAULTS
    ),
BASELINE_SECTION
TRAIN_SECTION
        // Extended's action padding; default: the largest value of `delay`.
        // max_delay: 0,
    ),
EVAL_SECTION
    // The run writes to OUT_DIR/NAME/0000-...; relative to the current directory.
    out_dir: "runs",
)
"#;

const EVAL: &str = r#"// Evaluations of trained checkpoints: checkpoints x strategies x delays x
// observability x seeds, numbered in that order (seeds vary fastest).
// `checkpoints` and `delays` are required; every other field is shown with
// its default. Check it with `delaylab scenario check FILE`; the format is
// described in delaylab-scenario(5).
Eval(
    // Names the output folder (default: the file name without `.ron`).
    name: "my-eval",
    // Checkpoint directories (as training runs write them), relative to the
    // current directory like out_dir. They are read when the evaluation
    // runs, not by `scenario check`.
    checkpoints: ["runs/my-run/0000-toy-pendulum-extended-d0-s0"],
    // Act with these strategies instead of each checkpoint's own (which is
    // the default, when the field is left out):
    // strategies: [Latent, Agnostic],
    // The delays to evaluate at, in agent steps (as in a study).
    delays: [Constant(0), Constant(2), Constant(5)],
    // Full, or VelocityMask(rho: R) (optional: mode: Drop or Zero, seed: S).
    observability: [Full],
    seeds: [0],
    eval: (
        episodes: 10,
        // Sample (as the paper's code) or Mean.
        mode: Sample,
    ),
    // Results go to OUT_DIR/NAME/INDEX-...; relative to the current directory.
    out_dir: "runs",
)
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_model_and_baseline_field_is_shown_with_its_default_in_the_templates() {
        let small = Preset::Small.config();
        for kind in [ScenarioKind::Train, ScenarioKind::Study] {
            let text = template(kind);
            for marker in [
                "MODEL_DEFAULTS",
                "BASELINE_SECTION",
                "BASELINE_DEFAULTS",
                "TRAIN_SECTION",
                "EVAL_SECTION",
            ] {
                assert!(!text.contains(marker), "{kind:?}: {marker}");
            }
            assert!(text.contains("checkpoint_every: 50_000,") && text.contains("every: 10_000,"));
            for field in MODEL_FIELDS {
                let shown = match small.field_text(field.name) {
                    Some(value) => format!("{}: {value},", field.name),
                    None => format!("{} (default: ", field.name),
                };
                assert!(text.contains(&shown), "{kind:?}: {shown}");
            }
            let sac = BaselineConfig::default();
            for field in BASELINE_FIELDS {
                let shown = match sac.field_text(field.name) {
                    Some(value) => format!("{}: {value},", field.name),
                    None => format!("{} (default: ", field.name),
                };
                assert!(text.contains(&shown), "{kind:?}: {shown}");
            }
        }
        let defaults = field_defaults(MODEL_FIELDS, |f| small.field_text(f), "        ");
        assert!(defaults.lines().all(|l| l.len() <= WIDTH));
    }
}
