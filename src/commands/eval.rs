//! `delaylab eval`: evaluates checkpoints, prints the paper-shaped table
//! (task x delay x strategy, mean +- standard error) and writes CSV and JSON.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use delaylab::delay::DelaySpec;
use delaylab::eval::{EvalEvent, EvalRequest, EvalRunsError, evaluate_checkpoint, evaluate_runs};
use delaylab::scenario::{self, Job, ScenarioKind};
use delaylab::session::checkpoint_dir;
use delaylab::strategy::Strategy;
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::EvalArgs;

pub fn run(args: EvalArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let device = args.device.parse().context("--device")?;
    let max = delaylab::scenario::MAX_EVAL_EPISODES;
    anyhow::ensure!(
        (1..=max).contains(&args.episodes),
        "--episodes {}: use 1 to {max}",
        args.episodes
    );
    let strategy: Option<Strategy> = args
        .strategy
        .as_deref()
        .map(str::parse)
        .transpose()
        .map_err(anyhow::Error::msg)
        .context("--strategy")?;
    let (results, out_dir) = if let Some(dir) = &args.checkpoint {
        let dir = checkpoint_dir(dir);
        let meta = delaylab::checkpoint::read_meta(&dir)?;
        let delays = match (&args.delay, &args.delay_dist) {
            (Some(text), _) => DelaySpec::parse_list(text).context("--delay")?,
            (None, Some(text)) => vec![DelaySpec::parse_one(text).context("--delay-dist")?],
            (None, None) => vec![meta.eval_delay.clone()],
        };
        let delays = delays
            .iter()
            .map(|d| {
                let d = d.load(Path::new(".")).context("--delay")?;
                d.validate().context("--delay")?;
                Ok(d)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let bar = ProgressBar::new(delays.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{wide_bar}] {pos}/{len} delays, ETA {eta}  {msg}")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        bar.enable_steady_tick(std::time::Duration::from_millis(120));
        let mut results = Vec::with_capacity(delays.len());
        for delay in delays {
            bar.set_message(format!(
                "{} at delay {} ({} episodes)",
                dir.display(),
                delay.label(),
                args.episodes
            ));
            let request = EvalRequest {
                delay,
                strategy,
                observability: None,
                episodes: args.episodes,
                mode: args.mode.into(),
                seed: args.seed,
                device,
            };
            results.push(evaluate_checkpoint(&dir, &request)?);
            bar.inc(1);
        }
        bar.finish_and_clear();
        let default_out = dir.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        (results, args.out.clone().unwrap_or(default_out))
    } else {
        let path = args.scenario.as_ref().expect("clap requires one of the two");
        let scenario = scenario::load(path)?;
        anyhow::ensure!(
            scenario.kind == ScenarioKind::Eval,
            "{} is a {} scenario: train it with `delaylab train`",
            path.display(),
            scenario.kind.name()
        );
        let bar = ProgressBar::new(scenario.runs.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{wide_bar}] {pos}/{len} evaluations, ETA {eta}  {msg}")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        let never = std::sync::atomic::AtomicBool::new(false);
        let results = evaluate_runs(&scenario.runs, strategy, device, &never, |event| match event {
            EvalEvent::Starting { run, .. } => {
                if let Job::Eval(job) = &run.job {
                    bar.set_message(job.checkpoint.display().to_string());
                }
            }
            EvalEvent::Done { .. } => bar.inc(1),
        })
        .map_err(|e| match e {
            EvalRunsError::Run {
                index,
                checkpoint,
                source,
            } => anyhow::Error::new(source).context(format!("run {index} ({})", checkpoint.display())),
            other => anyhow::Error::new(other),
        })?;
        bar.finish_and_clear();
        let default_out = scenario
            .runs
            .first()
            .and_then(|r| r.dir.parent())
            .map(Path::to_path_buf);
        (
            results,
            args.out.clone().or(default_out).unwrap_or_else(|| PathBuf::from(".")),
        )
    };
    let table = delaylab::eval::format_table(&results);
    write!(out, "{table}")?;
    let (csv, json) = delaylab::eval::append_results(&out_dir, &results)?;
    writeln!(
        out,
        "\nadded {} to {} and {}",
        delaylab::report::counted(results.len(), "evaluation"),
        json.display(),
        csv.display()
    )?;
    Ok(())
}
