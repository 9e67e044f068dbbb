use std::io::Write;

use anyhow::Context;
use delaylab::bench;

use crate::cli::{BenchCommand, ListFormat};

pub fn run(command: BenchCommand, out: &mut impl Write) -> anyhow::Result<()> {
    match command {
        BenchCommand::Update {
            learner,
            task,
            presets,
            devices,
            batch,
            seq_len,
            horizon,
            updates,
            width,
            starts,
            bins,
            strategy,
            delay,
            pixels,
            cnn_depth,
            parts,
            gemm_size,
            format,
        } => {
            match learner.as_str() {
                "dreamer" => {}
                "sac" => return sac_update(&task, &devices, batch, updates, width, gemm_size, format, out),
                other => anyhow::bail!("--learner {other}: expected dreamer or sac"),
            }
            let (batch, updates) = (batch.unwrap_or(16), updates.unwrap_or(3));
            anyhow::ensure!(parts.iter().all(|&p| p > 0), "--parts: each must be at least 1");
            anyhow::ensure!(
                (16..=8192).contains(&gemm_size),
                "--gemm-size {gemm_size}: use 16 to 8192"
            );
            let parts: Vec<Option<usize>> = if parts.is_empty() {
                vec![None]
            } else {
                parts.into_iter().map(Some).collect()
            };
            let frame = match pixels {
                Some(n) if n < 16 || !n.is_power_of_two() => {
                    anyhow::bail!("--pixels {n}: use a power of two of at least 16 (the encoder halves it to 4 x 4)")
                }
                n => n.map(delaylab::env::FrameShape::square),
            };
            let strategy: delaylab::strategy::Strategy =
                strategy.parse().map_err(anyhow::Error::msg).context("--strategy")?;
            anyhow::ensure!(
                strategy.has_world_model(),
                "--strategy {}: a model-free baseline; time its update with `--learner sac`",
                strategy.name()
            );
            anyhow::ensure!(
                batch > 0 && seq_len > 0 && horizon > 0,
                "--batch, --seq-len and --horizon must be at least 1"
            );
            if let Some(n) = bins {
                // The range a scenario file may set `model.bins` to.
                let field = delaylab::model::MODEL_FIELDS
                    .iter()
                    .find(|field| field.name == "bins")
                    .expect("bins is a model field");
                field
                    .range
                    .check("model.bins", n as f64, &n)
                    .map_err(|message| anyhow::anyhow!("--bins {n}: {message}"))?;
            }
            let starts = match starts.as_deref() {
                None => None,
                Some("all") => Some(None),
                Some(n) => Some(Some(n.parse::<usize>().ok().filter(|&n| n > 0).with_context(|| {
                    format!("--starts: expected `all` or a positive number, got `{n}`")
                })?)),
            };
            if format == ListFormat::Table {
                writeln!(
                    out,
                    "{:<12} {:<8} {:>10} {:>7} {:>7} {:>13} {:>11} {:>10} {:>12} {:>9} {:>9} {:>9} {:>8} {:>12} {:>9} {:>9}",
                    "model",
                    "device",
                    "shape",
                    "starts",
                    "parts",
                    "wm params",
                    "s/update",
                    "of it wm",
                    "first (s)",
                    "GFLOP",
                    "GFLOP/s",
                    "GEMM",
                    "of GEMM",
                    "beyond GEMM",
                    "nodes",
                    "allocs"
                )?;
            }
            for preset in &presets {
                let preset: delaylab::model::Preset =
                    preset.parse().map_err(anyhow::Error::msg).context("--presets")?;
                let mut config = preset.config();
                config.horizon = horizon;
                let mut label = preset.name().to_string();
                if let Some(w) = width {
                    anyhow::ensure!(w > 0, "--width must be at least 1");
                    config = config.with_width(w);
                    label = format!("{label}-{w}");
                }
                if let Some(s) = starts {
                    config.imagination_starts = s;
                }
                if let Some(bins) = bins {
                    config.bins = bins;
                    label = format!("{label}-b{bins}");
                }
                if let Some(depth) = cnn_depth {
                    anyhow::ensure!(depth > 0, "--cnn-depth must be at least 1");
                    config.cnn_depth = depth;
                    label = format!("{label}-c{depth}");
                }
                for device in &devices {
                    let device: delaylab::model::device::DeviceKind = device.parse().context("--devices")?;
                    for &parts in &parts {
                        let gemm = bench::gemm_gflops(device, gemm_size, 5)?;
                        let cost = bench::update_cost(&bench::UpdateCase {
                            config: &config,
                            strategy,
                            delay,
                            device,
                            batch,
                            seq_len,
                            updates,
                            frame,
                            parts,
                        })?;
                        let gflop = cost.flops.total() / 1e9;
                        let achieved = gflop / cost.seconds;
                        let fraction = achieved / gemm;
                        // The time the products would not take at the GEMM's rate.
                        let beyond_gemm = cost.seconds - gflop / gemm;
                        match format {
                            ListFormat::Table => {
                                writeln!(
                                    out,
                                    "{:<12} {:<8} {:>10} {:>7} {:>7} {:>13} {:>11.3} {:>10.3} {:>12.3} {:>9.2} {:>9.1} {:>9.1} {:>8} {:>12.3} {:>9} {:>9}",
                                    label,
                                    cost.device,
                                    format!("{batch}x{seq_len}+{}", strategy.imagined_steps(horizon, delay)),
                                    cost.starts,
                                    cost.parts,
                                    cost.world_model_params,
                                    cost.seconds,
                                    cost.world_model_seconds,
                                    cost.first_seconds,
                                    gflop,
                                    achieved,
                                    gemm,
                                    format!("{:.1}%", 100.0 * fraction),
                                    beyond_gemm,
                                    cost.autodiff_nodes,
                                    cost.allocations.map_or_else(|| "-".to_string(), |a| a.to_string()),
                                )?;
                            }
                            ListFormat::Json => {
                                let line = serde_json::json!({
                                    "preset": label,
                                    "device": cost.device,
                                    "strategy": strategy.name(),
                                    "delay": delay,
                                    "batch": batch,
                                    "seq_len": seq_len,
                                    "starts": cost.starts,
                                    "horizon": horizon,
                                    "bins": config.bins,
                                    "imagined_steps": strategy.imagined_steps(horizon, delay),
                                    "pixels": pixels,
                                    "parts": cost.parts,
                                    "world_model_params": cost.world_model_params,
                                    "seconds_per_update": cost.seconds,
                                    "updates_per_second": 1.0 / cost.seconds,
                                    "world_model_seconds": cost.world_model_seconds,
                                    "first_seconds": cost.first_seconds,
                                    "gflop_per_update": gflop,
                                    "flops_by_phase": cost.flops,
                                    "gflops_per_second": achieved,
                                    "gemm_size": gemm_size,
                                    "gemm_gflops_per_second": gemm,
                                    "gemm_fraction": fraction,
                                    "seconds_beyond_gemm": beyond_gemm,
                                    "autodiff_nodes_per_update": cost.autodiff_nodes,
                                    "allocations_per_update": cost.allocations,
                                });
                                writeln!(out, "{line}")?;
                            }
                        }
                        out.flush()?;
                    }
                }
            }
            // Every case ran in this process: its high-water mark is the
            // largest case's (the memory a run of it needs at the least).
            if format == ListFormat::Table
                && let Some(peak) = delaylab::learner::memory::peak_resident_bytes()
            {
                writeln!(
                    out,
                    "memory: {} at the most (resident, this process, all cases)",
                    delaylab::learner::memory::gib(peak)
                )?;
            }
            Ok(())
        }
        BenchCommand::Render { tasks, size, frames } => {
            anyhow::ensure!(frames > 0, "--frames must be at least 1");
            anyhow::ensure!(size > 0, "--size must be at least 1");
            let tasks: Vec<String> = if tasks.is_empty() {
                delaylab::env::task_names()
                    .into_iter()
                    .filter(|t| t.starts_with("dmc/"))
                    .map(String::from)
                    .collect()
            } else {
                tasks
            };
            // Both qualities of each task, one after the other: the full
            // quality's cost per frame as a multiple of the fast one's.
            writeln!(
                out,
                "{:<24} {:>8} {:>8} {:>12} {:>14} {:>14}",
                "task", "size", "quality", "frames/s", "steps/s", "cost vs fast"
            )?;
            for task in &tasks {
                let mut fast_fps = None;
                for quality in delaylab::env::RenderQuality::ALL {
                    let cost = bench::render_cost(task, size, quality, frames)?;
                    let base = *fast_fps.get_or_insert(cost.frames_per_second);
                    writeln!(
                        out,
                        "{:<24} {:>8} {:>8} {:>12.0} {:>14.0} {:>13.1}x",
                        task,
                        format!("{size}x{size}"),
                        quality.name(),
                        cost.frames_per_second,
                        cost.steps_per_second,
                        base / cost.frames_per_second
                    )?;
                    out.flush()?;
                }
            }
            Ok(())
        }
        BenchCommand::Act {
            presets,
            batches,
            delays,
            steps,
            width,
            device,
        } => {
            anyhow::ensure!(steps > 0, "--steps must be at least 1");
            anyhow::ensure!(batches.iter().all(|&b| b > 0), "--batches must be at least 1");
            let device: delaylab::model::device::DeviceKind = device.parse().context("--device")?;
            writeln!(
                out,
                "{:<12} {:<11} {:>6} {:>6} {:>12}",
                "model", "strategy", "delay", "batch", "ms / step"
            )?;
            for preset in &presets {
                let preset: delaylab::model::Preset =
                    preset.parse().map_err(anyhow::Error::msg).context("--presets")?;
                let mut config = preset.config();
                let mut label = preset.name().to_string();
                if let Some(w) = width {
                    anyhow::ensure!(w > 0, "--width must be at least 1");
                    config = config.with_width(w);
                    label = format!("{label}-{w}");
                }
                for strategy in delaylab::strategy::Strategy::WORLD_MODEL {
                    for &delay in &delays {
                        for &batch in &batches {
                            let seconds = bench::act_latency(&config, strategy, delay, batch, steps, device)?;
                            writeln!(
                                out,
                                "{:<12} {:<11} {:>6} {:>6} {:>12.3}",
                                label,
                                strategy.name(),
                                delay,
                                batch,
                                seconds * 1e3
                            )?;
                            out.flush()?;
                        }
                    }
                }
            }
            Ok(())
        }
        BenchCommand::Delay {
            task,
            delays,
            steps,
            rounds,
        } => {
            anyhow::ensure!(steps > 0, "--steps must be at least 1");
            if let Some(d) = delays.iter().find(|d| **d > delaylab::delay::MAX_DELAY) {
                anyhow::bail!("--delays: {d} exceeds the maximum delay {}", delaylab::delay::MAX_DELAY);
            }
            let rows = bench::delay_overhead(&task, &delays, steps, rounds)?;
            write!(out, "{}", bench::format_delay_overhead(&rows))?;
            Ok(())
        }
        BenchCommand::Env {
            tasks,
            steps,
            rounds,
            format,
        } => {
            anyhow::ensure!(steps > 0, "--steps must be at least 1");
            let rows = if tasks.is_empty() {
                bench::all_env_step_costs(steps, rounds)?
            } else {
                let mut rows = Vec::new();
                for task in &tasks {
                    let row = bench::env_step_cost(task, steps, rounds)?.with_context(|| {
                        format!("`{task}` is not a MuJoCo task: there is no raw physics to compare with")
                    })?;
                    rows.push(row);
                }
                rows
            };
            match format {
                ListFormat::Table => write!(out, "{}", bench::format_env_step_costs(&rows))?,
                ListFormat::Json => writeln!(out, "{}", serde_json::to_string_pretty(&rows)?)?,
            }
            Ok(())
        }
    }
}

/// `bench update --learner sac`: SAC's updates per second on `task`'s
/// sizes, with the FLOPs and the GEMM figure of the same run.
#[allow(clippy::too_many_arguments)]
fn sac_update(
    task: &str,
    devices: &[String],
    batch: Option<usize>,
    updates: Option<usize>,
    width: Option<usize>,
    gemm_size: usize,
    format: ListFormat,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    use delaylab::bench::sac::{SacCase, sac_update_cost};
    let (batch, updates) = (batch.unwrap_or(256), updates.unwrap_or(200));
    anyhow::ensure!(batch > 0 && updates > 0, "--batch and --updates must be at least 1");
    anyhow::ensure!(
        (16..=8192).contains(&gemm_size),
        "--gemm-size {gemm_size}: use 16 to 8192"
    );
    let mut config = delaylab::model::BaselineConfig::default();
    if let Some(w) = width {
        anyhow::ensure!(w > 0, "--width must be at least 1");
        config.units = w;
    }
    let env = delaylab::env::make(task).with_context(|| format!("--task {task}"))?;
    let spec = env.spec();
    anyhow::ensure!(spec.frame.is_none(), "--task {task}: SAC reads observation vectors");
    let (obs_dim, action_dim) = (spec.obs_dim(), spec.action_dim());
    if format == ListFormat::Table {
        writeln!(
            out,
            "{:<8} {:<8} {:<20} {:>6} {:>9} {:>11} {:>10} {:>8} {:>9} {:>9} {:>8}",
            "learner",
            "device",
            "task",
            "batch",
            "layers",
            "s/update",
            "updates/s",
            "GFLOP",
            "GFLOP/s",
            "GEMM",
            "of GEMM"
        )?;
    }
    for device in devices {
        let device: delaylab::model::device::DeviceKind = device.parse().context("--devices")?;
        let gemm = delaylab::bench::gemm_gflops(device, gemm_size, 5)?;
        let cost = sac_update_cost(&SacCase {
            config: &config,
            obs_dim,
            action_dim,
            batch,
            updates,
            device,
        })?;
        let gflop = cost.flop / 1e9;
        let achieved = gflop / cost.seconds;
        match format {
            ListFormat::Table => writeln!(
                out,
                "{:<8} {:<8} {:<20} {:>6} {:>9} {:>11.5} {:>10.1} {:>8.3} {:>9.1} {:>9.1} {:>7.1}%",
                "sac",
                device.name(),
                task,
                batch,
                format!("{}x{}", config.layers, config.units),
                cost.seconds,
                1.0 / cost.seconds,
                gflop,
                achieved,
                gemm,
                100.0 * achieved / gemm
            )?,
            ListFormat::Json => {
                let line = serde_json::json!({
                    "learner": "sac",
                    "device": device.name(),
                    "task": task,
                    "obs_dim": obs_dim,
                    "action_dim": action_dim,
                    "batch": batch,
                    "units": config.units,
                    "layers": config.layers,
                    "seconds_per_update": cost.seconds,
                    "updates_per_second": 1.0 / cost.seconds,
                    "gflop_per_update": gflop,
                    "gflops_per_second": achieved,
                    "gemm_size": gemm_size,
                    "gemm_gflops_per_second": gemm,
                    "gemm_fraction": achieved / gemm,
                });
                writeln!(out, "{line}")?;
            }
        }
        out.flush()?;
    }
    Ok(())
}
