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

/// The largest metrics file read back on resume (a row a log interval:
/// far more than any run writes).
pub const MAX_METRICS_BYTES: u64 = 1 << 30;

pub struct MetricsLog {
    csv: BufWriter<File>,
    jsonl: BufWriter<File>,
    events: super::tensorboard::EventWriter,
    /// The CSV's header as the file has it (`None`: not written yet).
    header: Option<String>,
    dir: PathBuf,
}

fn open_append(path: &Path) -> io::Result<File> {
    refuse_link(path)?;
    OpenOptions::new().create(true).append(true).open(path)
}

/// A run folder's file that is a symbolic link is not written through: its
/// target is not delaylab's to change.
fn refuse_link(path: &Path) -> io::Result<()> {
    match fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "{} is a symbolic link: delaylab writes only its own files in a run folder, never through a link",
                path.display()
            ),
        )),
        _ => Ok(()),
    }
}

/// Replaces `path` with `text` in one rename, after the new file is on
/// disk: a crash or a full disk leaves the old file or the new one, whole.
pub(crate) fn replace_file(path: &Path, text: &[u8]) -> io::Result<()> {
    refuse_link(path)?;
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let _ = fs::remove_file(&tmp);
    let mut file = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
    rewrite_point()?;
    let half = text.len() / 2;
    file.write_all(&text[..half])?;
    rewrite_point()?;
    file.write_all(&text[half..])?;
    file.sync_all()?;
    drop(file);
    rewrite_point()?;
    fs::rename(&tmp, path)?;
    rewrite_point()
}

thread_local! {
    static STOP_REWRITES_AT: std::cell::Cell<Option<usize>> = const { std::cell::Cell::new(None) };
    static REWRITE_POINT: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

/// Makes this thread's rewrites of history files stop at their `point`-th
/// step from now (each file: made, half written, written and synced,
/// renamed), leaving the files as a kill there would; `None`: no stop. For
/// the crash-injection test of resume.
#[doc(hidden)]
pub fn stop_rewrites_at(point: Option<usize>) {
    STOP_REWRITES_AT.with(|p| p.set(point));
    REWRITE_POINT.with(|p| p.set(0));
}

fn rewrite_point() -> io::Result<()> {
    let n = REWRITE_POINT.with(|p| {
        p.set(p.get() + 1);
        p.get()
    });
    if STOP_REWRITES_AT.with(std::cell::Cell::get) == Some(n) {
        return Err(io::Error::other(format!("stopped at rewrite point {n} (a test)")));
    }
    Ok(())
}

/// The file's text, `None` when there is none.
fn read_if_present(path: &Path) -> io::Result<Option<String>> {
    refuse_link(path)?;
    match crate::input::read_regular(path, MAX_METRICS_BYTES) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io::Error::new(e.kind(), format!("{}: {e}", path.display()))),
    }
}

/// Sets a file that is not delaylab's (or no longer fits) aside as
/// `NAME.N.EXT`, the first free N, so nothing in it is lost.
fn set_aside(path: &Path) -> io::Result<PathBuf> {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("metrics");
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let aside = (1..)
        .map(|n| path.with_file_name(format!("{stem}.{n}.{ext}")))
        .find(|p| fs::symlink_metadata(p).is_err())
        .expect("a free name");
    fs::rename(path, &aside)?;
    Ok(aside)
}

impl MetricsLog {
    /// Starts fresh logs in `dir`.
    pub fn create(dir: &Path) -> io::Result<Self> {
        fs::create_dir_all(dir)?;
        for name in [CSV_FILE, JSONL_FILE] {
            refuse_link(&dir.join(name))?;
        }
        Ok(Self {
            csv: BufWriter::new(File::create(dir.join(CSV_FILE))?),
            jsonl: BufWriter::new(File::create(dir.join(JSONL_FILE))?),
            events: super::tensorboard::EventWriter::create(dir, None)?,
            header: None,
            dir: dir.to_path_buf(),
        })
    }

    /// Continues the logs in `dir` from a checkpoint taken at
    /// `env_steps`: rows written after it (by a run that went on past its
    /// last checkpoint and then died) are dropped, as that stretch is
    /// trained again, and so is a damaged tail (a row cut short, a line
    /// with other columns). Each file is written again to a new name and
    /// renamed over the old one, so a kill or a full disk at any moment
    /// leaves the history whole; a CSV whose header is not delaylab's is set
    /// aside, not rewritten. TensorBoard's event files are cut back alike
    /// ([`super::tensorboard::cut_back`]).
    pub fn resume(dir: &Path, env_steps: u64) -> io::Result<Self> {
        let keep = |steps: Option<f64>| steps.is_some_and(|s| s <= env_steps as f64);
        let csv_path = dir.join(CSV_FILE);
        let mut header = None;
        if let Some(text) = read_if_present(&csv_path)? {
            let mut lines = text.split_inclusive('\n');
            match lines.next().map(|h| h.trim_end_matches(['\n', '\r'])) {
                Some(first) if first.starts_with("env_steps,") => {
                    let columns = first.split(',').count();
                    let mut kept = format!("{first}\n");
                    for line in lines.filter(|l| l.ends_with('\n')) {
                        let row = line.trim_end_matches(['\n', '\r']);
                        if row.split(',').count() == columns && keep(row.split(',').next().and_then(|v| v.parse().ok()))
                        {
                            kept.push_str(row);
                            kept.push('\n');
                        }
                    }
                    if kept != text {
                        replace_file(&csv_path, kept.as_bytes())?;
                    }
                    header = Some(first.to_string());
                }
                Some(_) => {
                    set_aside(&csv_path)?;
                }
                None => {}
            }
        }
        let jsonl_path = dir.join(JSONL_FILE);
        if let Some(text) = read_if_present(&jsonl_path)? {
            let kept: String = text
                .split_inclusive('\n')
                .filter(|line| line.ends_with('\n'))
                .filter(|line| {
                    let value: Option<serde_json::Value> = serde_json::from_str(line).ok();
                    keep(value.and_then(|v| v.get("env_steps").and_then(serde_json::Value::as_f64)))
                })
                .collect();
            if kept != text {
                replace_file(&jsonl_path, kept.as_bytes())?;
            }
        }
        super::tensorboard::cut_back(dir, env_steps)?;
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
        let names = row.iter().map(|(name, _)| *name).collect::<Vec<&str>>().join(",");
        match &self.header {
            Some(header) if *header == names => {}
            Some(_) => {
                // Other columns than the file's (a learner's metrics that
                // changed between builds): the old file is set aside whole
                // and a new one begins, rather than rows under the wrong
                // names.
                self.csv.flush()?;
                let path = self.dir.join(CSV_FILE);
                set_aside(&path)?;
                self.csv = BufWriter::new(open_append(&path)?);
                writeln!(self.csv, "{names}")?;
                self.header = Some(names);
            }
            None => {
                writeln!(self.csv, "{names}")?;
                self.header = Some(names);
            }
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

    fn rows(dir: &Path, steps: &[f64]) {
        let mut log = MetricsLog::create(dir).unwrap();
        for &s in steps {
            log.write(&vec![("env_steps", Some(s)), ("eval_return", Some(-s))], false)
                .unwrap();
        }
    }

    /// Each (tag, step) the event files hold, counted.
    fn event_points(dir: &Path) -> std::collections::BTreeMap<(String, i64), usize> {
        use prost::Message as _;
        let mut points = std::collections::BTreeMap::new();
        for entry in fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if !path
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
            {
                continue;
            }
            let bytes = fs::read(&path).unwrap();
            for record in super::super::tensorboard::records(&bytes) {
                let event = super::super::tensorboard::Event::decode(record).unwrap();
                for value in event.summary.iter().flat_map(|s| &s.value) {
                    *points.entry((value.tag.clone(), event.step)).or_insert(0) += 1;
                }
            }
        }
        points
    }

    /// Resume once truncated the histories and wrote them again in place: a
    /// kill in that moment erased 1,600 rows. Now the old file stays until
    /// the new one is whole; a damaged tail and rows past the checkpoint go;
    /// a header that is not ours is set aside.
    #[test]
    fn resume_cuts_the_histories_back_without_ever_losing_the_old_ones() {
        let dir = tempfile::tempdir().unwrap();
        rows(dir.path(), &[100.0, 200.0, 300.0]);
        // A row cut short by a kill, and one with other columns.
        let csv_path = dir.path().join(CSV_FILE);
        let mut text = fs::read_to_string(&csv_path).unwrap();
        text.push_str("150,9,9\n350,-3");
        fs::write(&csv_path, &text).unwrap();
        let mut log = MetricsLog::resume(dir.path(), 200).unwrap();
        log.write(&vec![("env_steps", Some(300.0)), ("eval_return", Some(-3.5))], false)
            .unwrap();
        drop(log);
        assert_eq!(
            fs::read_to_string(&csv_path).unwrap(),
            "env_steps,eval_return\n100,-100\n200,-200\n300,-3.5\n"
        );
        // No temporary file is left; TensorBoard sees step 300 once.
        let names: Vec<String> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
        let points = event_points(dir.path());
        assert_eq!(points.get(&("eval/return".to_string(), 300)), Some(&1), "{points:?}");
        assert!(points.values().all(|&n| n == 1), "{points:?}");

        // Someone else's CSV is set aside whole, not rewritten.
        fs::write(&csv_path, "time,temperature\n1,20\n").unwrap();
        drop(MetricsLog::resume(dir.path(), 200).unwrap());
        assert_eq!(
            fs::read_to_string(dir.path().join("metrics.1.csv")).unwrap(),
            "time,temperature\n1,20\n"
        );
    }

    /// A kill at every step of resume's start-up (each history file made,
    /// half written, written, renamed) leaves each file as it was or as it
    /// should become, never cut; the next resume then finishes the work.
    #[test]
    fn a_kill_anywhere_in_resume_leaves_every_history_whole() {
        let steps = [100.0, 200.0, 300.0, 400.0];
        let mut point = 1;
        loop {
            let dir = tempfile::tempdir().unwrap();
            rows(dir.path(), &steps);
            let read = |name: &str| fs::read_to_string(dir.path().join(name)).unwrap();
            let (csv, jsonl) = (read(CSV_FILE), read(JSONL_FILE));
            let events = event_points(dir.path());
            stop_rewrites_at(Some(point));
            let outcome = MetricsLog::resume(dir.path(), 200);
            stop_rewrites_at(None);
            let cut_csv = "env_steps,eval_return\n100,-100\n200,-200\n";
            assert!(
                [csv.as_str(), cut_csv].contains(&read(CSV_FILE).as_str()),
                "point {point}"
            );
            assert!(
                read(JSONL_FILE) == jsonl || read(JSONL_FILE).lines().count() == 2,
                "point {point}"
            );
            // Every event file decodes whole, with the old points or the cut.
            for entry in fs::read_dir(dir.path()).unwrap() {
                let path = entry.unwrap().path();
                let name = path.file_name().unwrap().to_string_lossy().into_owned();
                if name.starts_with("events.out.tfevents.") && !name.ends_with(".tmp") {
                    let bytes = fs::read(&path).unwrap();
                    let whole: usize = super::super::tensorboard::records(&bytes)
                        .iter()
                        .map(|r| r.len() + 16)
                        .sum();
                    assert_eq!(whole, bytes.len(), "point {point}: {name} is cut");
                }
            }
            let now = event_points(dir.path());
            assert!(now.keys().all(|k| events.contains_key(k)), "point {point}");
            drop(outcome);
            // Resumed again, without a stop: the cut histories.
            drop(MetricsLog::resume(dir.path(), 200).unwrap());
            assert_eq!(read(CSV_FILE), cut_csv, "point {point}");
            assert_eq!(read(JSONL_FILE).lines().count(), 2, "point {point}");
            let cut = event_points(dir.path());
            assert!(cut.keys().all(|(_, step)| *step <= 200), "point {point}: {cut:?}");
            if point > 12 {
                break;
            }
            point += 1;
        }
    }

    /// A write that fails in resume's start-up (a full disk; here the new
    /// file cannot be made) leaves the history as it was, whole.
    #[test]
    fn a_failed_rewrite_leaves_the_history_whole() {
        let dir = tempfile::tempdir().unwrap();
        rows(dir.path(), &[100.0, 200.0, 300.0]);
        let csv_path = dir.path().join(CSV_FILE);
        let before = fs::read_to_string(&csv_path).unwrap();
        // The temporary name taken by a folder that is not empty: the
        // rewrite fails before the rename.
        let blocker = dir.path().join("metrics.csv.tmp");
        fs::create_dir(&blocker).unwrap();
        fs::write(blocker.join("x"), "").unwrap();
        assert!(MetricsLog::resume(dir.path(), 200).is_err());
        assert_eq!(fs::read_to_string(&csv_path).unwrap(), before);
    }

    /// A metrics file that is a link is not written through.
    #[test]
    fn a_linked_history_is_refused_and_its_target_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("precious.txt");
        fs::write(&target, "mine").unwrap();
        let run = dir.path().join("run");
        fs::create_dir(&run).unwrap();
        std::os::unix::fs::symlink(&target, run.join(CSV_FILE)).unwrap();
        let e = MetricsLog::create(&run).err().unwrap().to_string();
        assert!(e.contains("symbolic link"), "{e}");
        let e = MetricsLog::resume(&run, 0).err().unwrap().to_string();
        assert!(e.contains("symbolic link"), "{e}");
        assert_eq!(fs::read_to_string(&target).unwrap(), "mine");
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
