//! The run's metrics: one row per logging interval, written to
//! `metrics.csv` and `metrics.jsonl` side by side, and as TensorBoard
//! scalars (`super::tensorboard`), flushed row by row, so a run that dies
//! keeps everything up to its last row.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

pub const CSV_FILE: &str = "metrics.csv";
pub const JSONL_FILE: &str = "metrics.jsonl";

/// A row: named values in a fixed order; `None` is an empty CSV cell and
/// a JSON null (an evaluation return on a row without an evaluation).
pub type Row = Vec<(&'static str, Option<f64>)>;

pub struct MetricsLog {
    csv: BufWriter<File>,
    jsonl: BufWriter<File>,
    events: super::tensorboard::EventWriter,
    header: bool,
    dir: PathBuf,
}

fn open_append(path: &Path) -> io::Result<File> {
    OpenOptions::new().create(true).append(true).open(path)
}

impl MetricsLog {
    /// Starts fresh logs in `dir`.
    pub fn create(dir: &Path) -> io::Result<Self> {
        fs::create_dir_all(dir)?;
        Ok(Self {
            csv: BufWriter::new(File::create(dir.join(CSV_FILE))?),
            jsonl: BufWriter::new(File::create(dir.join(JSONL_FILE))?),
            events: super::tensorboard::EventWriter::create(dir, None)?,
            header: false,
            dir: dir.to_path_buf(),
        })
    }

    /// Continues the logs in `dir` from a checkpoint taken at
    /// `env_steps`: rows written after it (by a run that went on past its
    /// last checkpoint and then died) are dropped, as that stretch is
    /// trained again.
    pub fn resume(dir: &Path, env_steps: u64) -> io::Result<Self> {
        let keep = |steps: Option<f64>| steps.is_some_and(|s| s <= env_steps as f64);
        let csv_path = dir.join(CSV_FILE);
        let mut header = false;
        if let Ok(text) = fs::read_to_string(&csv_path) {
            let mut lines = text.lines();
            let mut kept = String::new();
            if let Some(first) = lines.next() {
                kept.push_str(first);
                kept.push('\n');
                header = true;
            }
            for line in lines {
                if keep(line.split(',').next().and_then(|v| v.parse().ok())) {
                    kept.push_str(line);
                    kept.push('\n');
                }
            }
            fs::write(&csv_path, kept)?;
        }
        let jsonl_path = dir.join(JSONL_FILE);
        if let Ok(text) = fs::read_to_string(&jsonl_path) {
            let kept: String = text
                .lines()
                .filter(|line| {
                    let value: Option<serde_json::Value> = serde_json::from_str(line).ok();
                    keep(value.and_then(|v| v.get("env_steps").and_then(serde_json::Value::as_f64)))
                })
                .map(|line| format!("{line}\n"))
                .collect();
            fs::write(&jsonl_path, kept)?;
        }
        Ok(Self {
            csv: BufWriter::new(open_append(&csv_path)?),
            jsonl: BufWriter::new(open_append(&jsonl_path)?),
            events: super::tensorboard::EventWriter::create(dir, Some(env_steps))?,
            header,
            dir: dir.to_path_buf(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Appends a row (the first one also writes the CSV header).
    /// `prefill`: the row's interval was all random prefill, whose
    /// environment speed TensorBoard shows apart from training's.
    pub fn write(&mut self, row: &Row, prefill: bool) -> io::Result<()> {
        if !self.header {
            let names: Vec<&str> = row.iter().map(|(name, _)| *name).collect();
            writeln!(self.csv, "{}", names.join(","))?;
            self.header = true;
        }
        let cells: Vec<String> = row
            .iter()
            .map(|(_, v)| v.filter(|v| v.is_finite()).map(|v| v.to_string()).unwrap_or_default())
            .collect();
        writeln!(self.csv, "{}", cells.join(","))?;
        let object: serde_json::Map<String, serde_json::Value> = row
            .iter()
            .map(|(name, v)| {
                let value = v
                    .filter(|v| v.is_finite())
                    .and_then(serde_json::Number::from_f64)
                    .map_or(serde_json::Value::Null, serde_json::Value::Number);
                (name.to_string(), value)
            })
            .collect();
        writeln!(self.jsonl, "{}", serde_json::Value::Object(object))?;
        self.csv.flush()?;
        self.jsonl.flush()?;
        let step = row
            .iter()
            .find(|(name, _)| *name == "env_steps")
            .and_then(|(_, v)| *v)
            .unwrap_or(0.0) as u64;
        let tags: Vec<(String, f64)> = row
            .iter()
            .filter(|(name, _)| *name != "env_steps")
            .filter_map(|(name, v)| v.map(|v| (tensorboard_tag(name, prefill), v)))
            .collect();
        let scalars: Vec<(&str, f64)> = tags.iter().map(|(tag, v)| (tag.as_str(), *v)).collect();
        self.events.scalars(step, &scalars)
    }
}

/// A metric's TensorBoard tag: grouped by what it is (`eval/return`,
/// `loss/actor`, `speed/updates_per_second`, ...), so that TensorBoard
/// shows each group as a section. The CSV and JSON Lines keep the plain
/// names. The prefill's environment speed (random actions, no updates:
/// thousands of times training's) is a tag of its own, so that it does not
/// squash training's speed to a line.
pub fn tensorboard_tag(name: &str, prefill: bool) -> String {
    match name {
        "eval_return" => "eval/return".into(),
        "eval_return_std" => "eval/return_std".into(),
        "train_return" => "train/return".into(),
        "env_steps_per_second" if prefill => "speed/prefill_env_steps_per_second".into(),
        "env_steps_per_second" | "updates_per_second" | "wall_seconds" => format!("speed/{name}"),
        "updates" | "episodes" | "replay_steps" => format!("progress/{name}"),
        _ => match name.strip_suffix("_loss") {
            Some(what) => format!("loss/{what}"),
            None if name.ends_with("_grad_norm") => format!("gradients/{name}"),
            None => format!("agent/{name}"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tensorboard_tags_are_grouped_and_the_prefills_speed_is_apart() {
        assert_eq!(tensorboard_tag("eval_return", false), "eval/return");
        assert_eq!(tensorboard_tag("world_model_loss", false), "loss/world_model");
        assert_eq!(tensorboard_tag("temperature_loss", false), "loss/temperature");
        assert_eq!(tensorboard_tag("actor_grad_norm", false), "gradients/actor_grad_norm");
        assert_eq!(tensorboard_tag("kl", false), "agent/kl");
        assert_eq!(tensorboard_tag("updates_per_second", true), "speed/updates_per_second");
        assert_eq!(
            tensorboard_tag("env_steps_per_second", false),
            "speed/env_steps_per_second"
        );
        assert_eq!(
            tensorboard_tag("env_steps_per_second", true),
            "speed/prefill_env_steps_per_second"
        );
        assert_eq!(tensorboard_tag("replay_steps", false), "progress/replay_steps");
    }

    #[test]
    fn rows_go_to_both_files_and_resume_drops_rows_past_the_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = MetricsLog::create(dir.path()).unwrap();
        for steps in [100.0, 200.0, 300.0] {
            log.write(&vec![("env_steps", Some(steps)), ("eval_return", None)], false)
                .unwrap();
        }
        drop(log);
        let mut log = MetricsLog::resume(dir.path(), 200).unwrap();
        log.write(&vec![("env_steps", Some(250.0)), ("eval_return", Some(1.5))], false)
            .unwrap();
        let csv = fs::read_to_string(dir.path().join(CSV_FILE)).unwrap();
        assert_eq!(csv, "env_steps,eval_return\n100,\n200,\n250,1.5\n");
        // Two event files: the first session's and the resumed one's.
        let events = fs::read_dir(dir.path())
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .starts_with("events.out.tfevents.")
            })
            .count();
        assert_eq!(events, 2);
        let jsonl = fs::read_to_string(dir.path().join(JSONL_FILE)).unwrap();
        assert_eq!(
            jsonl,
            "{\"env_steps\":100.0,\"eval_return\":null}\n{\"env_steps\":200.0,\"eval_return\":null}\n\
             {\"env_steps\":250.0,\"eval_return\":1.5}\n"
        );
    }
}
