//! Scenario files: the shipped ones, a corpus of broken ones with the
//! expected message and place, arbitrary text (never a panic), and the
//! `delaylab scenario` commands.

mod common;

use std::path::{Path, PathBuf};

use common::{delaylab, repo};

use delaylab::delay::{DelaySpec, Observability};
use delaylab::scenario::{self, Job, Obs, Scenario, ScenarioKind, TrainJob};
use delaylab::strategy::Strategy;
use proptest::prelude::*;
use serde_json::Value;

fn load(path: &str) -> Scenario {
    scenario::load(&repo(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn train_jobs(s: &Scenario) -> Vec<&TrainJob> {
    s.runs
        .iter()
        .map(|r| match &r.job {
            Job::Train(t) => &**t,
            Job::Eval(_) => panic!("{}: an evaluation run", s.name),
        })
        .collect()
}

fn ron_files(dir: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .collect();
    files.sort();
    files
}

fn file_name(path: &Path) -> String {
    path.file_name().unwrap().to_string_lossy().into_owned()
}

/// Every file in scenarios/ with the number of runs it expands to.
const SHIPPED: [(&str, usize); 17] = [
    ("baselines-pendulum.ron", 3 * 2 * 3),
    ("checkpoint-cartpole.ron", 1),
    ("checkpoint-pendulum.ron", 1),
    ("dmc-proprio-table.ron", 6 * 4 * 4 * 5),
    ("dmc-vision-table.ron", 6 * 4 * 4 * 5),
    ("gym-table.ron", 4 * 4 * 4 * 5),
    ("quickstart.ron", 1),
    ("repro-dmc-cartpole-undelayed.ron", 3),
    ("repro-dmc-cartpole.ron", 6 * 4 * 3),
    ("repro-pendulum-undelayed.ron", 3),
    ("repro-pendulum.ron", 4 * 2 * 3),
    ("repro-random-delay-eval-d5.ron", 12 * 2),
    ("repro-random-delay-eval.ron", 12 * 3),
    ("repro-random-delay.ron", 4 * 3),
    ("repro-velocity-mask.ron", 5 * 2 * 3),
    ("sac-pendulum.ron", 3),
    ("velocity-mask.ron", 6 * 4 * 3),
];

#[test]
fn every_shipped_scenario_is_valid_and_expands_as_expected() {
    let files: Vec<String> = ron_files("scenarios").iter().map(|p| file_name(p)).collect();
    let listed: Vec<String> = SHIPPED.iter().map(|(f, _)| f.to_string()).collect();
    assert_eq!(files, listed, "scenarios/ and this table must agree");
    for (file, runs) in SHIPPED {
        let s = load(&format!("scenarios/{file}"));
        assert_eq!(s.runs.len(), runs, "{file}");
        assert_eq!(
            s.name,
            file.trim_end_matches(".ron"),
            "{file}: the name matches the file"
        );
        for (i, run) in s.runs.iter().enumerate() {
            assert_eq!(run.index, i);
        }
    }
}

#[test]
fn the_paper_tables_have_the_papers_settings() {
    let gym = load("scenarios/gym-table.ron");
    let tasks: std::collections::BTreeSet<&str> = train_jobs(&gym).iter().map(|t| t.task.as_str()).collect();
    assert_eq!(
        tasks.into_iter().collect::<Vec<_>>(),
        [
            "gym/HalfCheetah-v4",
            "gym/HumanoidStandup-v4",
            "gym/Reacher-v4",
            "gym/Swimmer-v4"
        ]
    );
    for t in train_jobs(&gym) {
        assert_eq!(
            (t.train.env_steps, t.train.action_repeat, t.train.train_ratio),
            (500_000, 1, 512.0)
        );
        assert_eq!((t.train.batch, t.train.seq_len, t.train.envs), (16, 64, 4));
        assert_eq!(t.model.preset, "small");
        assert_eq!(t.obs, Obs::Proprio);
    }
    let delays: std::collections::BTreeSet<usize> = gym.runs.iter().map(|r| r.delay.max_delay()).collect();
    assert_eq!(delays.into_iter().collect::<Vec<_>>(), [2, 5, 10, 20]);
    assert_eq!(gym.runs.iter().filter(|r| r.seed == 5).count(), 64);

    let proprio = load("scenarios/dmc-proprio-table.ron");
    for t in train_jobs(&proprio) {
        assert!(t.task.starts_with("dmc/"));
        // 500K frames = 250K agent steps at action repeat 2.
        assert_eq!(t.train.env_steps * t.train.action_repeat as u64, 500_000);
        assert_eq!(t.obs, Obs::Proprio);
    }
    let vision = load("scenarios/dmc-vision-table.ron");
    for t in train_jobs(&vision) {
        assert_eq!(t.train.env_steps * t.train.action_repeat as u64, 1_000_000);
        // The frames the paper's agents saw: dm_control's default rendering.
        assert_eq!(
            t.obs,
            Obs::Pixels {
                size: 64,
                quality: delaylab::env::RenderQuality::Full
            }
        );
    }

    let mask = load("scenarios/velocity-mask.ron");
    let rhos: Vec<f64> = mask
        .runs
        .iter()
        .filter(|r| r.seed == 1 && r.strategy() == Some(Strategy::Extended))
        .map(|r| match r.observability {
            Observability::VelocityMask { rho, .. } => rho,
            Observability::Full => panic!("full observability in the masking study"),
        })
        .collect();
    assert_eq!(rhos, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
    assert!(mask.runs.iter().all(|r| r.delay == DelaySpec::Constant(5)));

    let quick = load("scenarios/quickstart.ron");
    let t = train_jobs(&quick)[0];
    assert_eq!(quick.kind, ScenarioKind::Train);
    assert_eq!(t.model.preset, "tiny");
    assert!(t.train.env_steps <= 10_000, "a budget for about a minute on a laptop");
}

#[test]
fn agnostic_runs_train_undelayed() {
    let gym = load("scenarios/gym-table.ron");
    for run in &gym.runs {
        let Job::Train(t) = &run.job else { unreachable!() };
        if t.strategy == Strategy::Agnostic {
            assert_eq!(t.train_delay, DelaySpec::Constant(0));
            assert_ne!(run.delay, DelaySpec::Constant(0));
        } else {
            assert_eq!(t.train_delay, run.delay);
        }
    }
}

/// The broken corpus: file, line, column and a part of the message.
const BROKEN: &[(&str, usize, usize, &str)] = &[
    ("bad-name.ron", 3, 11, "name `my run/1` names a directory"),
    ("bare-delay-number.ron", 4, 14, "a delay is Constant(D)"),
    (
        "decimal-steps.ron",
        4,
        25,
        "expected a whole number, found the decimal `1.5e5`",
    ),
    (
        "delay-too-large.ron",
        4,
        36,
        "delay 1001 is out of range: delays are at most 1000",
    ),
    ("duplicate-seed.ron", 5, 19, "seed 1 is listed twice in `seeds`"),
    ("empty-delays.ron", 4, 13, "empty grid: `delays` is empty"),
    ("empty-file.ron", 2, 1, "the file has no scenario"),
    ("empty-strategies.ron", 4, 17, "empty grid: `strategies` is empty"),
    (
        "eval-episodes-huge.ron",
        4,
        22,
        "eval.episodes is 1000000000: it must be from 1 to 10000",
    ),
    ("eval-every.ron", 5, 25, "unknown field `every` in `eval`"),
    ("histogram-missing.ron", 4, 24, "histogram `no-such-histogram.txt`"),
    ("lowercase-strategy.ron", 4, 15, "did you mean `Memoryless`?"),
    (
        "max-delay-too-small.ron",
        6,
        24,
        "train.max_delay 10 is smaller than delay `20`",
    ),
    (
        "missing-comma.ron",
        4,
        5,
        "expected `,` or a closing bracket, found `delays`",
    ),
    ("missing-tasks.ron", 4, 1, "missing field `tasks`: Study(...) needs it"),
    ("model-override-zero.ron", 4, 37, "model.layers is 0"),
    (
        "negative-number.ron",
        4,
        24,
        "`-100` is out of range in `train.env_steps`",
    ),
    (
        "no-velocities.ron",
        4,
        20,
        "`toy/hardness-mdp` has no velocity components",
    ),
    ("not-ron.ron", 1, 1, "unknown scenario kind `task`"),
    (
        "pixels-on-gym.ron",
        4,
        10,
        "Pixels is for dmc/ tasks only, not `gym/Hopper-v4`",
    ),
    ("pixels-size.ron", 4, 23, "pixel size 100 is not supported"),
    (
        "prefill-too-large.ron",
        4,
        40,
        "train.prefill (5000) is larger than train.env_steps (1000)",
    ),
    ("rho-out-of-range.ron", 5, 63, "rho 1.2 is out of range"),
    (
        "seq-len-never-fits.ron",
        4,
        63,
        "the replay would never hold a whole sequence",
    ),
    (
        "trailing-text.ron",
        5,
        1,
        "unexpected text after the end of the scenario: `Train`",
    ),
    (
        "train-ratio-huge.ron",
        4,
        58,
        "train.train_ratio is 1e300: it must be a positive number of at most 100000",
    ),
    ("unclosed.ron", 5, 1, "unexpected end of the file"),
    ("uniform-empty.ron", 4, 12, "uniform delay range 8 to 2 is empty"),
    ("uniform-too-large.ron", 4, 33, "delay 5000 is out of range"),
    (
        "unknown-field.ron",
        5,
        5,
        "unknown field `seds` in Study(...); did you mean `seeds`?",
    ),
    (
        "unknown-kind.ron",
        2,
        1,
        "unknown scenario kind `Stduy`; did you mean `Study`?",
    ),
    (
        "unknown-nested-field.ron",
        6,
        9,
        "unknown field `env_step` in `train`; did you mean `env_steps`?",
    ),
    (
        "unknown-preset.ron",
        4,
        21,
        "unknown model preset \"smal\"; did you mean `small`?",
    ),
    (
        "unknown-strategy.ron",
        4,
        28,
        "unknown variant `Lattent` in `strategies[1]`; did you mean `Latent`?",
    ),
    (
        "unknown-task.ron",
        3,
        31,
        "unknown task `gym/HalfCheetah-v5`; did you mean `gym/HalfCheetah-v4`?",
    ),
    ("weights-infinite-total.ron", 4, 12, "with a positive, finite total"),
    (
        "weights-negative.ron",
        4,
        36,
        "delay weights must be finite and non-negative",
    ),
    (
        "wrong-type-seed.ron",
        5,
        16,
        "wrong type in `seeds[1]`: expected a whole number, found `\"2\"`",
    ),
    ("wrong-type-tasks.ron", 3, 12, "wrong type in `tasks`: expected a list"),
];

#[test]
fn every_broken_scenario_is_refused_with_its_place() {
    let files: Vec<String> = ron_files("tests/scenarios-broken")
        .iter()
        .map(|p| file_name(p))
        .collect();
    let listed: Vec<String> = BROKEN.iter().map(|(f, ..)| f.to_string()).collect();
    assert_eq!(files, listed, "tests/scenarios-broken/ and this table must agree");
    for &(file, line, column, part) in BROKEN {
        let path = repo(&format!("tests/scenarios-broken/{file}"));
        let err = scenario::load(&path).expect_err(file);
        assert_eq!(err.problems.len(), 1, "{file}: {err}");
        let p = &err.problems[0];
        assert_eq!((p.line, p.column), (Some(line), Some(column)), "{file}: {err}");
        assert!(p.message.contains(part), "{file}: `{}` lacks `{part}`", p.message);
        let shown = err.to_string();
        assert!(shown.contains(&format!("{file}:{line}:{column}: ")), "{shown}");
    }
}

/// Pieces of scenario text, for mutating valid files into nearly valid ones.
const TOKENS: &[&str] = &[
    "(",
    ")",
    "[",
    "]",
    ",",
    ":",
    "\"",
    "//",
    "/*",
    "*/",
    "-",
    ".",
    "_",
    "0",
    "1e999",
    "-1",
    "NaN",
    "inf",
    "Constant(",
    "Uniform(min: ",
    "Weighted([(",
    "Histogram(\"",
    "VelocityMask(rho: ",
    "Full",
    "Pixels(size: ",
    "tasks",
    "delays",
    "seeds",
    "Study(",
    "Train(",
    "Eval(",
    "r#\"",
    "\"#",
    "#![enable(implicit_some)]",
    "é",
    "\n",
    "18446744073709551616",
    "Some(",
    "None",
    "()",
    "{",
    "}",
    "b\"",
    "'x'",
];

fn shipped_texts() -> Vec<String> {
    let mut texts: Vec<String> = ron_files("scenarios")
        .iter()
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect();
    for kind in [ScenarioKind::Train, ScenarioKind::Eval, ScenarioKind::Study] {
        texts.push(scenario::template(kind).to_string());
    }
    texts
}

/// Parses without touching the file system beyond a scratch folder; the
/// only requirement is to return.
fn parse_any(text: &str) {
    let path = std::env::temp_dir().join("delaylab-proptest").join("scenario.ron");
    match scenario::parse(text, &path) {
        Ok(s) => {
            assert!(!s.runs.is_empty());
            let _ = scenario::format_runs(&s);
        }
        Err(e) => {
            assert!(!e.problems.is_empty());
            for p in &e.problems {
                assert!(!p.message.is_empty());
                assert!(p.line.is_some() && p.column.is_some(), "{e}");
            }
            let _ = e.to_string();
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
        parse_any(&text);
    }

    #[test]
    fn ron_like_text_never_panics(text in "[A-Za-z(){}\\[\\]:,\"'#!/*0-9._ \n-]{0,200}") {
        parse_any(&text);
    }

    #[test]
    fn mutated_valid_files_never_panic(
        which in 0usize..8,
        edits in proptest::collection::vec((any::<prop::sample::Index>(), 0usize..4, 0usize..TOKENS.len(), 0usize..12), 1..6),
    ) {
        let texts = shipped_texts();
        let mut text = texts[which % texts.len()].clone();
        for (at, op, token, len) in edits {
            let mut cut = at.index(text.len() + 1);
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            let mut end = (cut + len).min(text.len());
            while !text.is_char_boundary(end) {
                end += 1;
            }
            match op {
                0 => text.insert_str(cut, TOKENS[token]),
                1 => text.replace_range(cut..end, ""),
                2 => text.replace_range(cut..end, TOKENS[token]),
                _ => text.truncate(cut),
            }
        }
        parse_any(&text);
    }
}

#[test]
fn check_prints_the_runs() {
    let output = delaylab()
        .args(["scenario", "check"])
        .arg(repo("scenarios/velocity-mask.ron"))
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let text = String::from_utf8(output.stdout).unwrap();
    assert!(
        text.contains("study `velocity-mask`, 72 runs = 1 task x 4 strategies x 1 delay x 6 observability x 3 seeds"),
        "{text}"
    );
    assert!(text.contains("mask rho=0.4"), "{text}");
    assert!(text.contains("Agnostic runs train without delay"), "{text}");
    let rows = text.lines().filter(|l| l.contains("gym/HalfCheetah-v4")).count();
    assert_eq!(rows, 72, "{text}");
    let last = text.lines().find(|l| l.trim_start().starts_with("71 ")).unwrap();
    assert!(
        last.contains("agnostic") && last.contains("rho=1") && last.ends_with(" 3     1"),
        "{last}"
    );
}

#[test]
fn check_prints_json_for_scripts() {
    let output = delaylab()
        .args(["scenario", "check", "--format", "json"])
        .arg(repo("scenarios/gym-table.ron"))
        .output()
        .unwrap();
    assert!(output.status.success());
    let json: Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json["kind"], "study");
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 320);
    assert_eq!(runs[0]["index"], 0);
    assert_eq!(runs[0]["delay"]["Constant"], 2);
    assert_eq!(runs[0]["job"]["train"]["task"], "gym/HalfCheetah-v4");
    assert_eq!(runs[0]["job"]["train"]["train"]["train_ratio"], 512.0);
    let agnostic = runs
        .iter()
        .find(|r| r["job"]["train"]["strategy"] == "Agnostic")
        .unwrap();
    assert_eq!(agnostic["job"]["train"]["train_delay"]["Constant"], 0);
}

#[test]
fn check_reports_the_place_and_fails() {
    let output = delaylab()
        .args(["scenario", "check"])
        .arg(repo("tests/scenarios-broken/unknown-task.ron"))
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8(output.stderr).unwrap();
    assert!(
        stderr.contains("unknown-task.ron:3:31: unknown task `gym/HalfCheetah-v5`"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let output = delaylab()
        .args(["scenario", "check", "/nonexistent.ron"])
        .output()
        .unwrap();
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("cannot read"));
}

#[test]
fn every_template_passes_check() {
    let dir = tempfile::tempdir().unwrap();
    for kind in ["train", "eval", "study"] {
        let output = delaylab().args(["scenario", "new", kind]).output().unwrap();
        assert!(output.status.success());
        let text = String::from_utf8(output.stdout).unwrap();
        assert!(text.starts_with("//"), "annotated: {text}");
        let path = dir.path().join(format!("{kind}.ron"));
        std::fs::write(&path, &text).unwrap();
        let check = delaylab().args(["scenario", "check"]).arg(&path).output().unwrap();
        assert!(
            check.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&check.stderr)
        );
        assert!(
            String::from_utf8(check.stdout)
                .unwrap()
                .contains(&format!("{kind} `my-"))
        );
    }
    let default = delaylab().args(["scenario", "new"]).output().unwrap();
    assert_eq!(
        String::from_utf8(default.stdout).unwrap(),
        scenario::template(ScenarioKind::Study)
    );
    let output = delaylab().args(["scenario", "new", "party"]).output().unwrap();
    assert!(!output.status.success());
}
