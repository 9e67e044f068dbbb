use std::io::Write;

use anyhow::Context;
use delaylab::bench;

use crate::cli::{BenchCommand, ListFormat};

pub fn run(command: BenchCommand, out: &mut impl Write) -> anyhow::Result<()> {
    match command {
        BenchCommand::Update {
            presets,
            devices,
            batch,
            seq_len,
            horizon,
            updates,
        } => {
            anyhow::ensure!(
                batch > 0 && seq_len > 0 && horizon > 0,
                "--batch, --seq-len and --horizon must be at least 1"
            );
            writeln!(
                out,
                "{:<7} {:<8} {:>10} {:>13} {:>11} {:>10} {:>12}",
                "preset", "device", "shape", "wm params", "s/update", "of it wm", "first (s)"
            )?;
            for preset in &presets {
                let preset: delaylab::model::Preset =
                    preset.parse().map_err(anyhow::Error::msg).context("--presets")?;
                for device in &devices {
                    let device: delaylab::model::device::DeviceKind = device.parse().context("--devices")?;
                    let cost = bench::update_cost(preset, device, batch, seq_len, horizon, updates)?;
                    writeln!(
                        out,
                        "{:<7} {:<8} {:>10} {:>13} {:>11.3} {:>10.3} {:>12.3}",
                        cost.preset,
                        cost.device,
                        format!("{batch}x{seq_len}+{horizon}"),
                        cost.world_model_params,
                        cost.seconds,
                        cost.world_model_seconds,
                        cost.first_seconds
                    )?;
                    out.flush()?;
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
