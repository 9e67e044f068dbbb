//! Labels, run folder names and the table of runs that
//! `delaylab scenario check` prints.

use std::fmt::Write as _;

use super::*;
use crate::env::MaskMode;

pub(super) fn trim_float(x: f64) -> String {
    let text = format!("{x}");
    if text.len() > 8 { format!("{x:.4}") } else { text }
}

/// A short label of a delay, for tables: `5`, `uniform 2-8`,
/// `weighted 2-5`, `hist FILE` ([`DelaySpec::label`]).
pub fn delay_label(delay: &DelaySpec) -> String {
    delay.label()
}

/// A short label of an observability, for tables: `full`,
/// `mask rho=0.4`, with `zero` and `seed S` when not the defaults.
pub fn observability_label(o: &Observability) -> String {
    match o {
        Observability::Full => "full".into(),
        Observability::VelocityMask { rho, mode, seed } => {
            let mut label = format!("mask rho={}", trim_float(*rho));
            if *mode == MaskMode::Zero {
                label.push_str(" zero");
            }
            if *seed != 0 {
                let _ = write!(label, " seed {seed}");
            }
            label
        }
    }
}

fn clean_slug(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '-'
            }
        })
        .collect()
}

fn slug_delay(delay: &DelaySpec) -> String {
    match delay {
        DelaySpec::Constant(d) => format!("d{d}"),
        DelaySpec::Uniform { min, max } => format!("du{min}-{max}"),
        DelaySpec::Weighted(pairs) => {
            let min = pairs.iter().map(|(d, _)| *d).min().unwrap_or(0);
            let max = pairs.iter().map(|(d, _)| *d).max().unwrap_or(0);
            format!("dw{min}-{max}")
        }
        DelaySpec::Histogram(path) => {
            format!(
                "dh-{}",
                path.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            )
        }
    }
}

fn slug_observability(o: &Observability) -> String {
    match o {
        Observability::Full => String::new(),
        Observability::VelocityMask { rho, mode, seed } => {
            let mut slug = format!("-rho{}", trim_float(*rho));
            if *mode == MaskMode::Zero {
                slug.push('z');
            }
            if *seed != 0 {
                let _ = write!(slug, "m{seed}");
            }
            slug
        }
    }
}

pub(super) fn slug_train(job: &TrainJob, delay: &DelaySpec, o: &Observability, seed: u64) -> String {
    clean_slug(&format!(
        "{}-{}-{}{}-s{seed}",
        job.task.replace('/', "-"),
        job.strategy.name(),
        slug_delay(delay),
        slug_observability(o)
    ))
}

pub(super) fn slug_eval(job: &EvalJob, checkpoint: &Path, delay: &DelaySpec, o: &Observability, seed: u64) -> String {
    let name = checkpoint
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let strategy = job.strategy.map_or("own", Strategy::name);
    clean_slug(&format!(
        "{name}-{strategy}-{}{}-s{seed}",
        slug_delay(delay),
        slug_observability(o)
    ))
}

/// The expanded list of runs as a table, with the shared settings and the
/// expansion order: what `delaylab scenario check` prints.
pub fn format_runs(scenario: &Scenario) -> String {
    let mut out = String::new();
    let n = scenario.runs.len();
    let _ = write!(
        out,
        "{}: {} `{}`, {n} run{}",
        scenario.path.display(),
        scenario.kind.name(),
        scenario.name,
        if n == 1 { "" } else { "s" }
    );
    if !scenario.axes.is_empty() {
        let sizes: Vec<String> = scenario.axes.iter().map(Axis::describe).collect();
        let _ = write!(out, " = {}", sizes.join(" x "));
    }
    out.push('\n');
    if !scenario.axes.is_empty() {
        let names: Vec<&str> = scenario.axes.iter().map(|a| a.name).collect();
        let _ = writeln!(
            out,
            "Runs are numbered over {}, in file order, the last varying fastest.",
            names.join(" x ")
        );
    }
    out.push('\n');
    match scenario.kind {
        ScenarioKind::Train | ScenarioKind::Study => format_train_runs(scenario, &mut out),
        ScenarioKind::Eval => format_eval_runs(scenario, &mut out),
    }
    out
}

fn format_train_runs(scenario: &Scenario, out: &mut String) {
    let jobs: Vec<(&Run, &TrainJob)> = scenario
        .runs
        .iter()
        .filter_map(|r| match &r.job {
            Job::Train(t) => Some((r, &**t)),
            Job::Eval(_) => None,
        })
        .collect();
    let rows: Vec<[String; 8]> = jobs
        .iter()
        .map(|(r, t)| {
            [
                r.index.to_string(),
                t.task.clone(),
                t.strategy.name().to_string(),
                delay_label(&r.delay),
                delay_label(&t.train_delay),
                observability_label(&r.observability),
                r.seed.to_string(),
                t.train.action_repeat.to_string(),
            ]
        })
        .collect();
    let header = [
        "run",
        "task",
        "strategy",
        "delay",
        "trains at",
        "observability",
        "seed",
        "repeat",
    ];
    write_table(out, &header, &rows);
    let Some((run, job)) = jobs.first() else {
        return;
    };
    let is_baseline = |t: &TrainJob| crate::strategy::Strategy::BASELINES.contains(&t.strategy);
    let world_model = jobs.iter().find(|(_, t)| !is_baseline(t));
    let baseline = jobs.iter().find(|(_, t)| is_baseline(t));
    // The train line is the world-model runs' where there are any.
    let t = &world_model.map_or(job, |(_, t)| t).train;
    let _ = writeln!(out, "\nSettings of every run:");
    if let Some((_, wm)) = world_model {
        let m = &wm.model;
        let _ = writeln!(
            out,
            "  model  {}: deter {}, units {}, layers {}, stoch {}, classes {}, cnn_depth {}, horizon {}",
            m.preset,
            m.config.deter,
            m.config.units,
            m.config.layers,
            m.config.stoch,
            m.config.classes,
            m.config.cnn_depth,
            m.config.horizon
        );
    }
    if let Some((_, b)) = baseline {
        let c = &b.baseline.config;
        let _ = write!(
            out,
            "  baseline  {}: {} x {} units, gamma {}",
            b.baseline.preset,
            c.layers,
            c.units,
            trim_float(c.gamma)
        );
        if world_model.is_some() {
            // Their batch and ratio, which may differ from the train line's.
            let _ = write!(
                out,
                "; batch {} transitions, train ratio {}",
                b.train.batch,
                trim_float(b.train.train_ratio)
            );
        }
        out.push('\n');
    }
    let _ = writeln!(
        out,
        "  train  {} agent steps, train ratio {}, {} env{}, batch {} x {}, prefill {}, checkpoint {}",
        t.env_steps,
        trim_float(t.train_ratio),
        t.envs,
        if t.envs == 1 { "" } else { "s" },
        t.batch,
        t.seq_len,
        t.prefill,
        every(t.checkpoint_every)
    );
    let _ = writeln!(
        out,
        "  eval   {} episodes {}, {} actions",
        run.eval.episodes,
        every(run.eval.every),
        match run.eval.mode {
            ActMode::Sample => "sampled",
            ActMode::Mean => "mean",
        }
    );
    let _ = writeln!(
        out,
        "  obs    {}",
        match job.obs {
            Obs::Proprio => "proprio (the task's vector)".to_string(),
            Obs::Pixels { size, quality } => format!("pixels {size} x {size}, rendered {}", quality.name()),
        }
    );
    let extended: Vec<usize> = jobs
        .iter()
        .filter(|(_, t)| t.strategy.actor_reads_pending())
        .map(|(_, t)| t.train.max_delay)
        .collect();
    if let (Some(lo), Some(hi)) = (extended.iter().min(), extended.iter().max()) {
        let pad = if lo == hi {
            lo.to_string()
        } else {
            format!("{lo} to {hi}, each run's largest delay")
        };
        let mut readers: Vec<&str> = Vec::new();
        for (_, t) in jobs.iter().filter(|(_, t)| t.strategy.actor_reads_pending()) {
            if !readers.contains(&t.strategy.title()) {
                readers.push(t.strategy.title());
            }
        }
        let _ = writeln!(
            out,
            "  the actors that read pending actions ({}) take them padded to {pad}",
            readers.join(", ")
        );
    }
    let _ = writeln!(
        out,
        "  out    {}{}",
        run.dir.parent().map(|p| p.display().to_string()).unwrap_or_default(),
        std::path::MAIN_SEPARATOR
    );
    if jobs.iter().any(|(_, t)| t.strategy.trains_undelayed()) {
        let _ = writeln!(
            out,
            "\nAgnostic runs train without delay (\"trains at\" 0); their grid delay is the delay they are evaluated at."
        );
    }
}

fn every(steps: u64) -> String {
    if steps == 0 {
        "only at the end".into()
    } else {
        format!("every {steps} agent steps")
    }
}

fn format_eval_runs(scenario: &Scenario, out: &mut String) {
    let rows: Vec<[String; 6]> = scenario
        .runs
        .iter()
        .filter_map(|r| match &r.job {
            Job::Eval(e) => Some([
                r.index.to_string(),
                e.checkpoint.display().to_string(),
                e.strategy.map_or("(checkpoint's)", Strategy::name).to_string(),
                delay_label(&r.delay),
                observability_label(&r.observability),
                r.seed.to_string(),
            ]),
            Job::Train(_) => None,
        })
        .collect();
    write_table(
        out,
        &["run", "checkpoint", "strategy", "delay", "observability", "seed"],
        &rows,
    );
    if let Some(run) = scenario.runs.first() {
        let _ = writeln!(
            out,
            "\nSettings of every run:\n  eval   {} episodes, {} actions\n  out    {}{}",
            run.eval.episodes,
            match run.eval.mode {
                ActMode::Sample => "sampled",
                ActMode::Mean => "mean",
            },
            run.dir.parent().map(|p| p.display().to_string()).unwrap_or_default(),
            std::path::MAIN_SEPARATOR
        );
    }
}

fn write_table<const N: usize>(out: &mut String, header: &[&str; N], rows: &[[String; N]]) {
    let mut widths = header.map(str::len);
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let line = |out: &mut String, cells: &mut dyn Iterator<Item = &str>| {
        let mut text = String::new();
        for (i, (cell, w)) in cells.zip(widths).enumerate() {
            if i == 0 {
                let _ = write!(text, "{cell:>w$}");
            } else {
                let _ = write!(text, "  {cell:<w$}");
            }
        }
        let _ = writeln!(out, "{}", text.trim_end());
    };
    line(out, &mut header.iter().copied());
    for row in rows {
        line(out, &mut row.iter().map(String::as_str));
    }
}
