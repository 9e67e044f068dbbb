use std::io::Write;

use super::*;

fn parse_at(text: &str) -> Result<Scenario, ScenarioError> {
    parse(text, Path::new("dir/test.ron"))
}

fn ok(text: &str) -> Scenario {
    match parse_at(text) {
        Ok(s) => s,
        Err(e) => panic!("{e}\nin:\n{text}"),
    }
}

/// The one problem of a broken text: (line, column, message).
fn problem(text: &str) -> (usize, usize, String) {
    let err = parse_at(text).expect_err(text);
    assert_eq!(err.problems.len(), 1, "{err}");
    let p = &err.problems[0];
    (p.line.unwrap(), p.column.unwrap(), p.message.clone())
}

/// Line and column of the first occurrence of `needle` (1-based).
fn place_of(text: &str, needle: &str) -> (usize, usize) {
    let at = text
        .find(needle)
        .unwrap_or_else(|| panic!("`{needle}` not in the text"));
    line_col(text, at)
}

fn assert_problem_at(text: &str, needle: &str, message_part: &str) {
    let (line, col, message) = problem(text);
    assert_eq!((line, col), place_of(text, needle), "{message}");
    assert!(message.contains(message_part), "`{message}` lacks `{message_part}`");
}

fn train_job(run: &Run) -> &TrainJob {
    match &run.job {
        Job::Train(t) => t,
        Job::Eval(_) => panic!("not a training run"),
    }
}

#[test]
fn a_minimal_study_takes_the_defaults() {
    let s = ok(r#"Study(tasks: ["gym/HalfCheetah-v4"], delays: [Constant(5)])"#);
    assert_eq!(s.kind, ScenarioKind::Study);
    assert_eq!(s.name, "test");
    assert_eq!(s.runs.len(), 4, "all four strategies, full observability, seed 0");
    let run = &s.runs[0];
    let job = train_job(run);
    assert_eq!(job.strategy, Strategy::Extended);
    assert_eq!(run.observability, Observability::Full);
    assert_eq!(run.seed, 0);
    assert_eq!(job.obs, Obs::Proprio);
    assert_eq!(job.model, ModelChoice::preset("small").unwrap());
    assert_eq!(job.train.env_steps, 500_000);
    assert_eq!(job.train.train_ratio, 512.0);
    assert_eq!((job.train.envs, job.train.batch, job.train.seq_len), (4, 16, 64));
    assert_eq!(job.train.action_repeat, 1);
    assert_eq!(job.train.max_delay, 5);
    assert_eq!(
        run.eval,
        EvalConfig {
            episodes: 10,
            every: 10_000,
            mode: ActMode::Sample
        }
    );
    assert_eq!(
        run.dir,
        PathBuf::from("runs/test/0000-gym-HalfCheetah-v4-extended-d5-s0")
    );
}

#[test]
fn the_design_sketch_example_is_valid() {
    let s = ok(
        r#"Study(name: "masking", tasks: ["gym/HalfCheetah-v4"], strategies: [Extended, Latent], delays: [Constant(5)], seeds: [1, 2, 3])"#,
    );
    assert_eq!(s.runs.len(), 6);
    assert_eq!(s.name, "masking");
}

#[test]
fn expansion_order_is_tasks_strategies_delays_observability_seeds() {
    let s = ok(r#"Study(
        tasks: ["toy/pendulum", "dmc/cheetah-run"],
        strategies: [Latent, Agnostic],
        delays: [Constant(1), Uniform(min: 2, max: 4), Weighted([(3, 1.0), (6, 2.0)])],
        observability: [Full, VelocityMask(rho: 0.5, mode: Zero, seed: 4)],
        seeds: [7, 8],
    )"#);
    assert_eq!(s.runs.len(), 2 * 2 * 3 * 2 * 2);
    let names: Vec<&str> = s.axes.iter().map(|a| a.name).collect();
    assert_eq!(names, ["tasks", "strategies", "delays", "observability", "seeds"]);
    for (i, run) in s.runs.iter().enumerate() {
        assert_eq!(run.index, i);
        let (t, rest) = (i / 24, i % 24);
        let (st, rest) = (rest / 12, rest % 12);
        let (d, rest) = (rest / 4, rest % 4);
        let (o, n) = (rest / 2, rest % 2);
        let job = train_job(run);
        assert_eq!(job.task, ["toy/pendulum", "dmc/cheetah-run"][t]);
        assert_eq!(job.strategy, [Strategy::Latent, Strategy::Agnostic][st]);
        assert_eq!(run.delay.max_delay(), [1, 4, 6][d]);
        assert_eq!(matches!(run.observability, Observability::Full), o == 0);
        assert_eq!(run.seed, [7, 8][n]);
        // Agnostic trains undelayed; the others at the grid's delay.
        if job.strategy == Strategy::Agnostic {
            assert_eq!(job.train_delay, DelaySpec::Constant(0));
        } else {
            assert_eq!(job.train_delay, run.delay);
        }
        assert_eq!(job.train.action_repeat, if t == 1 { 2 } else { 1 });
        assert_eq!(job.train.max_delay, run.delay.max_delay());
    }
    let dirs: std::collections::HashSet<_> = s.runs.iter().map(|r| r.dir.clone()).collect();
    assert_eq!(dirs.len(), s.runs.len(), "every run has its own folder");
    assert!(
        s.runs[47]
            .dir
            .ends_with("0047-dmc-cheetah-run-agnostic-dw3-6-rho0.5zm4-s8"),
        "{:?}",
        s.runs[47].dir
    );
}

#[test]
fn a_minimal_training_file_is_one_run() {
    let s = ok(r#"Train(task: "toy/pendulum")"#);
    assert_eq!(s.kind, ScenarioKind::Train);
    assert_eq!(s.runs.len(), 1);
    assert!(s.axes.is_empty());
    let job = train_job(&s.runs[0]);
    assert_eq!(
        (job.strategy, &job.train_delay),
        (Strategy::Extended, &DelaySpec::Constant(0))
    );
    let s = ok(
        r#"Train(task: "dmc/walker-walk", strategy: Agnostic, delay: Constant(7), train: (action_repeat: 4, max_delay: 9))"#,
    );
    let job = train_job(&s.runs[0]);
    assert_eq!(job.train_delay, DelaySpec::Constant(0));
    assert_eq!(s.runs[0].delay, DelaySpec::Constant(7));
    assert_eq!((job.train.action_repeat, job.train.max_delay), (4, 9));
}

#[test]
fn evaluations_expand_over_checkpoints() {
    let s = ok(r#"Eval(checkpoints: ["runs/a/0000", "runs/a/0001"], delays: [Constant(0), Constant(3)])"#);
    assert_eq!(s.kind, ScenarioKind::Eval);
    assert_eq!(s.runs.len(), 4);
    let Job::Eval(job) = &s.runs[3].job else { panic!() };
    assert_eq!(job.checkpoint, PathBuf::from("runs/a/0001"));
    assert_eq!(job.strategy, None);
    assert_eq!(s.runs[3].eval.every, 0);
    let s = ok(
        r#"Eval(checkpoints: ["c"], strategies: [Latent, Agnostic], delays: [Constant(1)], eval: (episodes: 3, mode: Mean))"#,
    );
    assert_eq!(
        s.runs.iter().map(Run::strategy).collect::<Vec<_>>(),
        [Some(Strategy::Latent), Some(Strategy::Agnostic)]
    );
    assert_eq!(s.runs[0].eval.mode, ActMode::Mean);
    assert_problem_at(
        r#"Eval(checkpoints: ["c"], strategies: [], delays: [Constant(1)])"#,
        "[]",
        "empty grid",
    );
    let (_, _, message) = problem(r#"Eval(checkpoints: ["c"], delays: [Constant(1)], eval: (every: 5))"#);
    assert!(message.contains("unknown field `every` in `eval`"), "{message}");
}

#[test]
fn model_presets_and_overrides() {
    let s = ok(r#"Train(task: "toy/pendulum", model: (preset: "tiny", deter: 32, horizon: 5))"#);
    let m = &train_job(&s.runs[0]).model;
    let tiny = crate::model::Preset::Tiny.config();
    assert_eq!(
        (m.preset.as_str(), m.config.deter, m.config.units, m.config.horizon),
        ("tiny", 32, tiny.units, 5)
    );
    let resolved = m.resolve();
    assert_eq!((resolved.deter, resolved.units, resolved.horizon), (32, tiny.units, 5));
    assert_eq!(resolved.gamma, tiny.gamma);
    // The scenario's preset names are the model's presets.
    assert_eq!(PRESETS, crate::model::Preset::ALL.map(|p| p.name()));
    for p in PRESETS {
        assert!(ModelChoice::preset(p).is_some());
    }
    let text = "Train(\n  task: \"toy/pendulum\",\n  model: (preset: \"smal\"),\n)";
    assert_problem_at(text, "\"smal\"", "did you mean `small`?");
    let text = "Train(task: \"toy/pendulum\", model: (layers: 0))";
    assert_problem_at(text, "0))", "model.layers is 0");
    // The critic's learning rate follows the actor's unless it is given.
    assert_eq!(resolved.critic_lr(), tiny.actor_critic_lr);
    let s = ok(r#"Train(task: "toy/pendulum", model: (preset: "tiny", actor_critic_lr: 2e-4, critic_lr: 1e-3))"#);
    let resolved = train_job(&s.runs[0]).model.resolve();
    assert_eq!((resolved.actor_critic_lr, resolved.critic_lr()), (2e-4, 1e-3));
    let text = "Train(task: \"toy/pendulum\", model: (critic_lr: 0.0))";
    assert_problem_at(text, "0.0))", "model.critic_lr is 0");
}

#[test]
fn semantic_errors_point_at_the_value() {
    // Unknown task, with the close names.
    let text = "Study(\n    tasks: [\"gym/HalfCheetah-v4\", \"gym/Hoper-v4\"],\n    delays: [Constant(5)],\n)";
    assert_problem_at(text, "\"gym/Hoper-v4\"", "did you mean `gym/Hopper-v4`?");
    let (_, _, message) = problem(r#"Train(task: "qqqq")"#);
    assert!(message.contains("the tasks are gym/HalfCheetah-v4"), "{message}");
    // A delay past MAX_DELAY, at the number.
    let text = "Study(tasks: [\"toy/pendulum\"],\n  delays: [Constant(2), Constant(1001)])";
    assert_problem_at(text, "1001", "delay 1001 is out of range");
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Uniform(min: 2, max: 5000)])";
    assert_problem_at(text, "5000", "delay 5000 is out of range");
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Weighted([(1, 1.0), (2000, 1.0)])])";
    assert_problem_at(text, "2000", "delay 2000 is out of range");
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Weighted([(1, 1.0), (2, -1.0)])])";
    assert_problem_at(text, "-1.0", "weights must be finite and non-negative");
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Uniform(min: 5, max: 2)])";
    assert_problem_at(text, "Uniform", "range 5 to 2 is empty");
    // Empty grids, at the empty list.
    let text = "Study(tasks: [\"toy/pendulum\"],\n delays: [],\n)";
    assert_problem_at(text, "[],", "empty grid: `delays` is empty");
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Constant(1)], seeds: [])";
    assert_problem_at(text, "[])", "empty grid: `seeds` is empty");
    // rho outside [0, 1], at the number.
    let text =
        "Study(tasks: [\"toy/pendulum\"], delays: [Constant(1)],\n  observability: [Full, VelocityMask(rho: 1.25)])";
    assert_problem_at(text, "1.25", "rho 1.25 is out of range");
    // A task without velocities cannot be masked.
    let text = "Train(task: \"toy/hardness-mdp\", observability: VelocityMask(rho: 0.0))";
    assert_problem_at(text, "VelocityMask", "no velocity components");
    // Pixels on a Gym task, at `obs`; a bad size at the size.
    let text =
        "Study(tasks: [\"dmc/cheetah-run\", \"gym/Swimmer-v4\"], delays: [Constant(1)],\n  obs: Pixels(size: 64))";
    assert_problem_at(text, "Pixels", "`gym/Swimmer-v4`");
    let text = "Train(task: \"dmc/cheetah-run\", obs: Pixels(size: 48))";
    assert_problem_at(text, "48", "pixel size 48");
    // Pixels cannot have their velocities masked.
    let text = "Train(task: \"dmc/cheetah-run\", observability: VelocityMask(rho: 0.5), obs: Pixels(size: 64))";
    assert_problem_at(text, "Pixels", "pixel observations have none");
    // A duplicate, at the second one.
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Constant(1)], seeds: [3, 4, 3])";
    assert_problem_at(text, "3])", "seed 3 is listed twice");
    // Training settings.
    let text = "Train(task: \"toy/pendulum\", train: (env_steps: 10, prefill: 20))";
    assert_problem_at(text, "20", "larger than train.env_steps");
    let text = "Train(task: \"toy/pendulum\", train: (train_ratio: 0))";
    assert_problem_at(text, "0)", "train_ratio is 0");
    let text = "Train(task: \"toy/pendulum\", delay: Constant(9), train: (max_delay: 3))";
    assert_problem_at(text, "3)", "max_delay 3 is smaller than delay `9`");
    // A non-Extended study does not need the padding.
    ok("Study(tasks: [\"toy/pendulum\"], strategies: [Latent], delays: [Constant(9)], train: (max_delay: 3))");
    let text = "Train(name: \"a/b\", task: \"toy/pendulum\")";
    assert_problem_at(text, "\"a/b\"", "names a directory");
    let text = "Train(task: \"toy/pendulum\", eval: (episodes: 0))";
    assert_problem_at(text, "0)", "eval.episodes is 0: it must be from 1 to 10000");
}

#[test]
fn a_default_value_breaking_a_rule_points_at_its_section() {
    // prefill's default (2500) is larger than env_steps: the place is the
    // `train` section, the nearest written value.
    let text = "Train(task: \"toy/pendulum\",\n  train: (env_steps: 100))";
    assert_problem_at(text, "(env_steps", "train.prefill (2500)");
}

#[test]
fn every_problem_is_reported_in_file_order() {
    let text = "Study(\n  tasks: [\"gym/Nope-v4\"],\n  delays: [Constant(2000)],\n  seeds: [],\n  model: (preset: \"huge\"),\n)";
    let err = parse_at(text).unwrap_err();
    let lines: Vec<usize> = err.problems.iter().map(|p| p.line.unwrap()).collect();
    assert_eq!(lines, [2, 3, 4, 5], "{err}");
    let shown = err.to_string();
    assert!(
        shown.starts_with("4 problems in the scenario:\ndir/test.ron:2:11: unknown task"),
        "{shown}"
    );
}

#[test]
fn ron_errors_name_the_field_and_suggest() {
    let text = "Study(\n  tasks: [\"toy/pendulum\"],\n  delays: [Constant(1)],\n  seds: [1],\n)";
    assert_problem_at(
        text,
        "seds",
        "unknown field `seds` in Study(...); did you mean `seeds`?",
    );
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Constant(1)], train: (\n  env_step: 5))";
    assert_problem_at(
        text,
        "env_step",
        "unknown field `env_step` in `train`; did you mean `env_steps`?",
    );
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Constant(1)], strategies: [Extended, Lattent])";
    assert_problem_at(
        text,
        "Lattent",
        "unknown variant `Lattent` in `strategies[1]`; did you mean `Latent`?",
    );
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Constant(1)], seeds: [1, \"two\"])";
    assert_problem_at(
        text,
        "\"two\"",
        "wrong type in `seeds[1]`: expected a whole number, found `\"two\"`",
    );
    let text = "Study(tasks: \"toy/pendulum\", delays: [Constant(1)])";
    assert_problem_at(text, "\"toy", "expected a list `[...]`");
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [3])";
    assert_problem_at(text, "3]", "a delay is Constant(D)");
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Constant(-3)])";
    assert_problem_at(text, "-3", "negative numbers are not allowed");
    let text = "Train(task: \"toy/pendulum\", train: (env_steps: 2.5))";
    assert_problem_at(text, ".5", "found the decimal `2.5`");
    let text = "Stduy(tasks: [])";
    assert_problem_at(text, "Stduy", "unknown scenario kind `Stduy`; did you mean `Study`?");
    let text = "// comment\n(tasks: [])";
    assert_problem_at(text, "(tasks", "expected the scenario kind");
    // At the end of the struct that lacks it.
    let text = "Study(delays: [Constant(1)])";
    let (line, col, message) = problem(text);
    assert_eq!((line, col), (1, text.len()));
    assert!(
        message.contains("missing field `tasks`: Study(...) needs it"),
        "{message}"
    );
    let (_, _, message) = problem("Train(task: \"toy/pendulum\", obs: Pixels)");
    assert!(message.contains("write Pixels(size: 64)"), "{message}");
    let text = "Train(task: \"toy/pendulum\", train: Tran(env_steps: 5))";
    assert_problem_at(text, "Tran(", "unexpected name `Tran` in `train`");
    let (_, _, message) = problem("Train(task: \"toy/pendulum\", seed: 1, seed: 2)");
    assert!(message.contains("field `seed` is given twice"), "{message}");
    let (line, _, message) = problem("Train(\n  task: \"toy/pendulum\",\n");
    assert!(message.contains("unexpected end of the file"), "{message}");
    assert!(line >= 2);
}

#[test]
fn ron_extensions_are_on() {
    // implicit_some: `name: "x"`, not `name: Some("x")`; both work.
    assert_eq!(ok(r#"Train(name: "x", task: "toy/pendulum")"#).name, "x");
    assert_eq!(ok(r#"Train(name: Some("x"), task: "toy/pendulum")"#).name, "x");
    // Comments, trailing commas, underscores, struct names.
    ok("/* a */ Train(task: \"toy/pendulum\", // b\n train: (env_steps: 1_000, prefill: 10,),)");
    ok("Train(task: \"toy/pendulum\", obs: Proprio, model: (preset: \"tiny\"), eval: (mode: Mean))");
    ok("Train(task: \"dmc/cheetah-run\", obs: Pixels())");
}

#[test]
fn histograms_are_read_relative_to_the_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("data")).unwrap();
    let mut f = std::fs::File::create(dir.path().join("data/lat.txt")).unwrap();
    writeln!(f, "# delay count\n2 10\n7 5").unwrap();
    let path = dir.path().join("s.ron");
    let text = r#"Study(tasks: ["toy/pendulum"], strategies: [Extended], delays: [Histogram("data/lat.txt")])"#;
    let s = parse(text, &path).unwrap();
    assert_eq!(s.runs[0].delay, DelaySpec::Histogram(dir.path().join("data/lat.txt")));
    assert_eq!(train_job(&s.runs[0]).train.max_delay, 7);

    let text = "Study(tasks: [\"toy/pendulum\"],\n  delays: [Histogram(\"data/missing.txt\")])";
    let err = parse(text, &path).unwrap_err();
    let p = &err.problems[0];
    assert_eq!((p.line, p.column), (Some(2), Some(22)), "{err}");
    assert!(
        p.message.contains("histogram `data/missing.txt`") && p.message.contains("cannot read"),
        "{err}"
    );

    let mut f = std::fs::File::create(dir.path().join("data/bad.txt")).unwrap();
    writeln!(f, "2 10\nthree 5").unwrap();
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Histogram(\"data/bad.txt\")])";
    let err = parse(text, &path).unwrap_err();
    assert!(
        err.problems[0].message.contains("bad.txt:2: `three` is not a delay"),
        "{err}"
    );
    let text = "Study(tasks: [\"toy/pendulum\"], delays: [Histogram(\"data\")])";
    assert!(parse(text, &path).unwrap_err().to_string().contains("not a file"));
}

#[test]
fn grids_past_the_limit_are_refused() {
    let seeds: Vec<String> = (0..500).map(|s| s.to_string()).collect();
    let delays: Vec<String> = (0..60).map(|d| format!("Constant({d})")).collect();
    let text = format!(
        "Study(tasks: [\"toy/pendulum\"], delays: [{}], seeds: [{}])",
        delays.join(", "),
        seeds.join(", ")
    );
    let err = parse_at(&text).unwrap_err();
    assert!(err.to_string().contains("the grid is too large"), "{err}");
}

#[test]
fn templates_are_valid() {
    let dir = tempfile::tempdir().unwrap();
    for kind in [ScenarioKind::Train, ScenarioKind::Eval, ScenarioKind::Study] {
        let s = parse(&template(kind), &dir.path().join("t.ron")).unwrap_or_else(|e| panic!("{kind:?}: {e}"));
        assert_eq!(s.kind, kind);
        assert!(!format_runs(&s).is_empty());
    }
}

#[test]
fn files_are_checked_before_reading() {
    let missing = load(Path::new("/nonexistent/s.ron")).unwrap_err();
    assert!(missing.to_string().contains("cannot read"), "{missing}");
    let dir = tempfile::tempdir().unwrap();
    assert!(load(dir.path()).unwrap_err().to_string().contains("not a file"));
    let path = dir.path().join("bin.ron");
    std::fs::write(&path, b"Train(task: \"toy/\xff\")").unwrap();
    let err = load(&path).unwrap_err();
    assert_eq!(
        (err.problems[0].line, err.problems[0].column),
        (Some(1), Some(18)),
        "{err}"
    );
    assert!(err.to_string().contains("not UTF-8"));
}

#[test]
fn the_table_says_what_agnostic_trains_at() {
    let s = ok(r#"Study(tasks: ["toy/pendulum"], strategies: [Latent, Agnostic], delays: [Constant(3)])"#);
    let table = format_runs(&s);
    assert!(
        table.contains("2 runs = 1 task x 2 strategies x 1 delay x 1 observability x 1 seed"),
        "{table}"
    );
    let agnostic = table.lines().find(|l| l.contains("agnostic")).unwrap();
    let cells: Vec<&str> = agnostic.split_whitespace().collect();
    assert_eq!(&cells[..5], ["1", "toy/pendulum", "agnostic", "3", "0"], "{table}");
    assert!(table.contains("Agnostic runs train without delay"), "{table}");
}

#[test]
fn baselines_in_a_study_take_their_own_batch_and_ratio() {
    let s = ok(r#"Study(
        tasks: ["dmc/cartpole-balance"],
        strategies: [Extended, Sac, DcAc],
        delays: [Constant(2)],
        baseline: (preset: "sac", batch: 256, train_ratio: 128),
        train: (batch: 16, seq_len: 32, train_ratio: 256),
    )"#);
    let trains: Vec<(Strategy, usize, f64)> = s
        .runs
        .iter()
        .map(|r| {
            let job = train_job(r);
            (job.strategy, job.train.batch, job.train.train_ratio)
        })
        .collect();
    assert_eq!(
        trains,
        [
            (Strategy::Extended, 16, 256.0),
            (Strategy::Sac, 256, 128.0),
            (Strategy::DcAc, 256, 128.0)
        ]
    );
    // `scenario check` shows both: the world-model runs' train line and
    // the baselines' own batch and ratio.
    let shown = format_runs(&s);
    assert!(shown.contains("batch 16 x 32"), "{shown}");
    assert!(
        shown.contains("baseline  sac: 2 x 256 units, gamma 0.99; batch 256 transitions, train ratio 128"),
        "{shown}"
    );
    // Unset, the train section's.
    let s = ok(r#"Study(tasks: ["toy/pendulum"], strategies: [Sac], delays: [Constant(2)], train: (batch: 64))"#);
    assert_eq!(train_job(&s.runs[0]).train.batch, 64);
    // Checked like every field.
    assert_problem_at(
        r#"Study(tasks: ["toy/pendulum"], delays: [Constant(2)], baseline: (batch: 0))"#,
        "0))",
        "baseline.batch is 0: it must be from 1",
    );
}

#[test]
fn pixel_observations_take_a_render_quality() {
    use crate::env::{FrameShape, RenderQuality};
    let text =
        |obs: &str| format!(r#"Train(task: "dmc/cartpole-balance", strategy: Latent, delay: Constant(2), obs: {obs})"#);
    let fast = ok(&text("Pixels(size: 64)"));
    assert_eq!(train_job(&fast.runs[0]).obs.frame(), Some(FrameShape::square(64)));
    let full = ok(&text("Pixels(size: 32, quality: Full)"));
    let job = train_job(&full.runs[0]);
    assert_eq!(
        job.obs.frame(),
        Some(FrameShape::square(32).with_quality(RenderQuality::Full))
    );
    assert!(format_runs(&full).contains("pixels 32 x 32, rendered full"));
    let (_, _, message) = problem(&text("Pixels(size: 64, quality: Pretty)"));
    assert!(message.contains("Pretty") && message.contains("Fast"), "{message}");
}

#[test]
fn an_exponent_in_a_whole_number_and_a_byte_order_mark_are_named_for_what_they_are() {
    let text = "Train(task: \"toy/pendulum\", strategy: Latent, delay: Constant(1), seed: 1e3)";
    assert_problem_at(
        text,
        "1e3",
        "in `seed`: expected a whole number (such as 1000 or 50_000), found `1e3`",
    );
    let text = "Train(task: \"toy/pendulum\", strategy: Latent, delay: Constant(1), train: (env_steps: 5e4))";
    assert_problem_at(text, "5e4", "in `train.env_steps`: expected a whole number");
    let with_mark = "\u{feff}Train(task: \"toy/pendulum\", strategy: Latent, delay: Constant(1))";
    assert_eq!(ok(with_mark).runs.len(), 1);
}
