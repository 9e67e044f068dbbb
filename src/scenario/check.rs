//! The rules a parsed scenario must follow, each broken rule reported at
//! the value that breaks it, and the expansion into runs.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::locate::{Node, Path as ValuePath, line_col};
use super::table::{delay_label, observability_label, slug_eval, slug_train};
use super::*;
use crate::delay::{DelaySpecError, MAX_DELAY};

/// Checks a parsed scenario and expands it; the problems are in file order.
pub(super) fn check(file: &ScenarioFile, text: &str, tree: Node, path: &Path) -> Result<Scenario, Vec<InputError>> {
    let mut checker = Checker {
        path,
        text,
        tree,
        base: path.parent().map(Path::to_path_buf).unwrap_or_default(),
        problems: Vec::new(),
        velocities: HashMap::new(),
    };
    let scenario = checker.scenario(file);
    match scenario {
        Some(s) if checker.problems.is_empty() => Ok(s),
        _ => {
            if checker.problems.is_empty() {
                checker.error(&ValuePath::root(), "the scenario could not be expanded");
            }
            let mut problems = checker.problems;
            problems.sort_by_key(|p| (p.line, p.column));
            Err(problems)
        }
    }
}

/// Checks values against the rules and locates what breaks them.
struct Checker<'a> {
    path: &'a Path,
    text: &'a str,
    tree: Node,
    base: PathBuf,
    problems: Vec<InputError>,
    /// Number of velocity components per task, once asked.
    velocities: HashMap<String, Option<usize>>,
}

fn root() -> ValuePath {
    ValuePath::root()
}

impl Checker<'_> {
    /// Records a problem at the value at `at` or, when the file does not
    /// write that value (a default), at the nearest value around it.
    fn error(&mut self, at: &ValuePath, message: impl Into<String>) {
        if self.problems.len() >= MAX_PROBLEMS {
            return;
        }
        let mut path = at.clone();
        let offset = loop {
            if let Some(node) = self.tree.find(&path) {
                break node.start;
            }
            if path.0.pop().is_none() {
                break 0;
            }
        };
        let (line, column) = line_col(self.text, offset);
        self.problems.push(InputError {
            path: self.path.to_path_buf(),
            line: Some(line),
            column: Some(column),
            message: message.into(),
        });
    }

    fn scenario(&mut self, file: &ScenarioFile) -> Option<Scenario> {
        match file {
            ScenarioFile::Train(f) => self.train_file(f),
            ScenarioFile::Eval(f) => self.eval_file(f),
            ScenarioFile::Study(f) => self.study_file(f),
        }
    }

    fn name(&mut self, name: &Option<String>) -> String {
        match name {
            Some(name) => {
                if let Err(why) = check_name(name) {
                    self.error(&root().field("name"), format!("name `{name}` {why}"));
                }
                name.clone()
            }
            None => {
                let stem = self
                    .path
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let cleaned: String = stem
                    .chars()
                    .map(|c| {
                        if c.is_ascii_alphanumeric() || "._-".contains(c) {
                            c
                        } else {
                            '-'
                        }
                    })
                    .collect();
                let cleaned = cleaned.trim_start_matches('.').to_string();
                if cleaned.is_empty() {
                    "scenario".to_string()
                } else {
                    cleaned
                }
            }
        }
    }

    fn out_dir(&mut self, out_dir: &Option<PathBuf>) -> PathBuf {
        match out_dir {
            Some(dir) if dir.as_os_str().is_empty() => {
                self.error(
                    &root().field("out_dir"),
                    "out_dir is empty: name a directory such as \"runs\"",
                );
                PathBuf::new()
            }
            Some(dir) => dir.clone(),
            None => PathBuf::from(file::DEFAULT_OUT_DIR),
        }
    }

    fn train_file(&mut self, f: &TrainFile) -> Option<Scenario> {
        let name = self.name(&f.name);
        let out = self.out_dir(&f.out_dir).join(&name);
        let tasks = std::slice::from_ref(&f.task);
        self.task(&f.task, &root().field("task"));
        let delay = self.delay(&f.delay, &root().field("delay"));
        self.observability(&f.observability, &root().field("observability"), tasks);
        self.obs(&f.obs, tasks, std::slice::from_ref(&f.observability));
        let model = self.model(&f.model);
        let eval = self.eval_section(&f.eval);
        self.check_train(&f.train);
        if let Some(delay) = &delay {
            self.max_delay(&f.train, &[f.strategy], std::slice::from_ref(delay));
        }
        let ((delay, max), model) = (delay?, model?);
        if !self.problems.is_empty() {
            return None;
        }
        let job = train_job(
            &f.task,
            f.strategy,
            &delay,
            f.obs,
            model,
            train_config(&f.train, &f.task, max),
        );
        let run = Run {
            index: 0,
            dir: out.join(format!(
                "{:04}-{}",
                0,
                slug_train(&job, &delay, &f.observability, f.seed)
            )),
            delay,
            observability: f.observability.clone(),
            seed: f.seed,
            eval,
            job: Job::Train(Box::new(job)),
        };
        Some(Scenario {
            path: self.path.to_path_buf(),
            name,
            kind: ScenarioKind::Train,
            axes: Vec::new(),
            runs: vec![run],
        })
    }

    fn study_file(&mut self, f: &StudyFile) -> Option<Scenario> {
        let name = self.name(&f.name);
        let out = self.out_dir(&f.out_dir).join(&name);
        if self.non_empty(&f.tasks, "tasks", "task") {
            for (i, task) in f.tasks.iter().enumerate() {
                self.task(task, &root().field("tasks").index(i));
            }
            self.unique(&f.tasks, "tasks", |t| format!("task `{t}`"));
        }
        if self.non_empty(&f.strategies, "strategies", "strategy") {
            self.unique(&f.strategies, "strategies", |s| format!("strategy {s:?}"));
        }
        let delays = self.delays(&f.delays);
        self.observabilities(&f.observability, &f.tasks);
        self.seeds(&f.seeds);
        self.obs(&f.obs, &f.tasks, &f.observability);
        let model = self.model(&f.model);
        let eval = self.eval_section(&f.eval);
        self.check_train(&f.train);
        if let Some(delays) = &delays {
            self.max_delay(&f.train, &f.strategies, delays);
        }
        let axes = vec![
            Axis {
                name: "tasks",
                len: f.tasks.len(),
            },
            Axis {
                name: "strategies",
                len: f.strategies.len(),
            },
            Axis {
                name: "delays",
                len: f.delays.len(),
            },
            Axis {
                name: "observability",
                len: f.observability.len(),
            },
            Axis {
                name: "seeds",
                len: f.seeds.len(),
            },
        ];
        let total = self.total(&axes)?;
        let (delays, model) = (delays?, model?);
        if !self.problems.is_empty() {
            return None;
        }
        let width = index_width(total);
        let mut runs = Vec::with_capacity(total);
        for task in &f.tasks {
            for &strategy in &f.strategies {
                for (delay, max) in &delays {
                    for observability in &f.observability {
                        for &seed in &f.seeds {
                            let train = train_config(&f.train, task, *max);
                            let job = train_job(task, strategy, delay, f.obs, model.clone(), train);
                            let index = runs.len();
                            let slug = slug_train(&job, delay, observability, seed);
                            runs.push(Run {
                                index,
                                dir: out.join(format!("{index:0width$}-{slug}")),
                                delay: delay.clone(),
                                observability: observability.clone(),
                                seed,
                                eval: eval.clone(),
                                job: Job::Train(Box::new(job)),
                            });
                        }
                    }
                }
            }
        }
        Some(Scenario {
            path: self.path.to_path_buf(),
            name,
            kind: ScenarioKind::Study,
            axes,
            runs,
        })
    }

    fn eval_file(&mut self, f: &EvalFile) -> Option<Scenario> {
        let name = self.name(&f.name);
        let out = self.out_dir(&f.out_dir).join(&name);
        if self.non_empty(&f.checkpoints, "checkpoints", "checkpoint directory") {
            for (i, c) in f.checkpoints.iter().enumerate() {
                if c.as_os_str().is_empty() {
                    self.error(&root().field("checkpoints").index(i), "empty checkpoint name");
                }
            }
            self.unique(&f.checkpoints, "checkpoints", |c| {
                format!("checkpoint `{}`", c.display())
            });
        }
        let strategies: Vec<Option<Strategy>> = match &f.strategies {
            None => vec![None],
            Some(list) => {
                if self.non_empty(list, "strategies", "strategy") {
                    self.unique(list, "strategies", |s| format!("strategy {s:?}"));
                }
                list.iter().copied().map(Some).collect()
            }
        };
        let delays = self.delays(&f.delays);
        self.observabilities(&f.observability, &[]);
        self.seeds(&f.seeds);
        if f.eval.episodes == 0 {
            self.error(
                &root().field("eval").field("episodes"),
                "eval.episodes must be at least 1",
            );
        }
        let eval = EvalConfig {
            episodes: f.eval.episodes,
            every: 0,
            mode: f.eval.mode,
        };
        let axes = vec![
            Axis {
                name: "checkpoints",
                len: f.checkpoints.len(),
            },
            Axis {
                name: "strategies",
                len: strategies.len(),
            },
            Axis {
                name: "delays",
                len: f.delays.len(),
            },
            Axis {
                name: "observability",
                len: f.observability.len(),
            },
            Axis {
                name: "seeds",
                len: f.seeds.len(),
            },
        ];
        let total = self.total(&axes)?;
        let delays = delays?;
        if !self.problems.is_empty() {
            return None;
        }
        let width = index_width(total);
        let mut runs = Vec::with_capacity(total);
        for checkpoint in &f.checkpoints {
            for &strategy in &strategies {
                for (delay, _) in &delays {
                    for observability in &f.observability {
                        for &seed in &f.seeds {
                            let index = runs.len();
                            let job = EvalJob {
                                checkpoint: checkpoint.clone(),
                                strategy,
                            };
                            let slug = slug_eval(&job, checkpoint, delay, observability, seed);
                            runs.push(Run {
                                index,
                                dir: out.join(format!("{index:0width$}-{slug}")),
                                delay: delay.clone(),
                                observability: observability.clone(),
                                seed,
                                eval: eval.clone(),
                                job: Job::Eval(job),
                            });
                        }
                    }
                }
            }
        }
        Some(Scenario {
            path: self.path.to_path_buf(),
            name,
            kind: ScenarioKind::Eval,
            axes,
            runs,
        })
    }

    /// The number of runs, refusing grids past [`MAX_RUNS`].
    fn total(&mut self, axes: &[Axis]) -> Option<usize> {
        let total = axes.iter().try_fold(1usize, |acc, a| acc.checked_mul(a.len));
        match total {
            Some(n) if n <= MAX_RUNS => Some(n),
            _ => {
                let sizes: Vec<String> = axes.iter().map(Axis::describe).collect();
                self.error(
                    &root(),
                    format!(
                        "the grid is too large: {} expand to more than {MAX_RUNS} runs",
                        sizes.join(" x ")
                    ),
                );
                None
            }
        }
    }

    /// An empty grid axis is an error at its field.
    fn non_empty<T>(&mut self, list: &[T], field: &str, what: &str) -> bool {
        if list.is_empty() {
            self.error(
                &root().field(field),
                format!("empty grid: `{field}` is empty; give at least one {what}"),
            );
        }
        !list.is_empty()
    }

    /// A value given twice in a grid axis would run the same point twice.
    fn unique<T: PartialEq>(&mut self, list: &[T], field: &str, describe: impl Fn(&T) -> String) {
        for (i, value) in list.iter().enumerate() {
            if let Some(first) = list[..i].iter().position(|v| v == value) {
                self.error(
                    &root().field(field).index(i),
                    format!(
                        "{} is listed twice in `{field}` (first at `{field}[{first}]`)",
                        describe(value)
                    ),
                );
            }
        }
    }

    fn task(&mut self, task: &str, at: &ValuePath) -> bool {
        let known = crate::env::task_names();
        if known.contains(&task) {
            return true;
        }
        let close = closest(task, known.iter().copied());
        let message = if close.is_empty() {
            format!("unknown task `{task}`; the tasks are {}", known.join(", "))
        } else {
            let close: Vec<String> = close.iter().map(|c| format!("`{c}`")).collect();
            format!(
                "unknown task `{task}`; did you mean {}? (`delaylab env list` shows every task)",
                close.join(" or ")
            )
        };
        self.error(at, message);
        false
    }

    /// Checks every delay; `None` when one is wrong.
    fn delays(&mut self, delays: &[DelaySpec]) -> Option<Vec<(DelaySpec, usize)>> {
        if !self.non_empty(delays, "delays", "delay, such as Constant(5)") {
            return None;
        }
        self.unique(delays, "delays", |d| format!("delay `{}`", delay_label(d)));
        let checked: Vec<_> = delays
            .iter()
            .enumerate()
            .map(|(i, d)| self.delay(d, &root().field("delays").index(i)))
            .collect();
        checked.into_iter().collect()
    }

    /// Checks a delay (reading a histogram); returns the run's form of it
    /// (a histogram path joined to the scenario's folder) and its largest
    /// value.
    fn delay(&mut self, delay: &DelaySpec, at: &ValuePath) -> Option<(DelaySpec, usize)> {
        let (resolved, loaded) = match delay {
            DelaySpec::Histogram(file) => {
                let full = self.base.join(file);
                if let Err(why) = check_histogram_file(&full) {
                    self.error(
                        &at.index(0),
                        format!("histogram `{}` ({}): {why}", file.display(), full.display()),
                    );
                    return None;
                }
                (DelaySpec::Histogram(full), delay.load(&self.base))
            }
            other => (other.clone(), other.validate().map(|()| other.clone())),
        };
        match loaded {
            Ok(loaded) => Some((resolved, loaded.max_delay())),
            Err(e) => {
                let place = match (&e, delay) {
                    (DelaySpecError::TooLarge { .. }, DelaySpec::Constant(_)) => at.index(0),
                    (DelaySpecError::TooLarge { .. }, DelaySpec::Uniform { .. }) => at.field("max"),
                    (DelaySpecError::TooLarge { got }, DelaySpec::Weighted(pairs)) => {
                        match pairs.iter().position(|(d, _)| d == got) {
                            Some(k) => at.index(0).index(k).index(0),
                            None => at.clone(),
                        }
                    }
                    (DelaySpecError::BadWeights(_), DelaySpec::Weighted(pairs)) => {
                        match pairs.iter().position(|(_, w)| !w.is_finite() || *w < 0.0) {
                            Some(k) => at.index(0).index(k).index(1),
                            None => at.clone(),
                        }
                    }
                    (_, DelaySpec::Histogram(_)) => at.index(0),
                    _ => at.clone(),
                };
                let message = match (&e, delay) {
                    (DelaySpecError::File(inner), DelaySpec::Histogram(_)) => format!("histogram {inner}"),
                    (DelaySpecError::BadWeights(_), _) => {
                        "delay weights must be finite and non-negative, with a positive total".to_string()
                    }
                    (DelaySpecError::TooLarge { got }, _) => {
                        format!("delay {got} is out of range: delays are at most {MAX_DELAY} agent steps")
                    }
                    _ => e.to_string(),
                };
                self.error(&place, message);
                None
            }
        }
    }

    fn observabilities(&mut self, list: &[Observability], tasks: &[String]) {
        if !self.non_empty(list, "observability", "observability, such as Full") {
            return;
        }
        self.unique(list, "observability", |o| {
            format!("observability `{}`", observability_label(o))
        });
        for (i, o) in list.iter().enumerate() {
            self.observability(o, &root().field("observability").index(i), tasks);
        }
    }

    fn observability(&mut self, o: &Observability, at: &ValuePath, tasks: &[String]) {
        let Observability::VelocityMask { rho, .. } = o else {
            return;
        };
        if !(0.0..=1.0).contains(rho) {
            self.error(
                &at.field("rho"),
                format!("rho {rho} is out of range: the masked fraction of velocities is from 0 to 1"),
            );
            return;
        }
        for task in tasks {
            if let Some(0) = self.velocity_count(task) {
                self.error(
                    at,
                    format!("`{task}` has no velocity components to mask; use observability Full for it"),
                );
            }
        }
    }

    /// Velocity components of a known task's observation.
    fn velocity_count(&mut self, task: &str) -> Option<usize> {
        if let Some(n) = self.velocities.get(task) {
            return *n;
        }
        let n = if crate::env::task_names().contains(&task) {
            crate::env::make(task)
                .ok()
                .map(|env| env.spec().velocity_indices().len())
        } else {
            None
        };
        self.velocities.insert(task.to_string(), n);
        n
    }

    fn seeds(&mut self, seeds: &[u64]) {
        if self.non_empty(seeds, "seeds", "seed") {
            self.unique(seeds, "seeds", |s| format!("seed {s}"));
        }
    }

    fn obs(&mut self, obs: &Obs, tasks: &[String], observabilities: &[Observability]) {
        let Obs::Pixels { size } = *obs else {
            return;
        };
        let at = root().field("obs");
        if observabilities.iter().any(|o| *o != Observability::Full) {
            self.error(
                &at,
                "velocity masking removes parts of the observation vector, and pixel observations have \
                 none: use obs: Proprio with a mask, or observability: Full with pixels"
                    .to_string(),
            );
        }
        if !(16..=256).contains(&size) || !size.is_power_of_two() {
            self.error(
                &at.field("size"),
                format!(
                    "pixel size {size} is not supported: use a power of two from 16 to 256 \
                     (the image encoder halves it down to 4 x 4)"
                ),
            );
        }
        let no_camera: Vec<&str> = tasks
            .iter()
            .filter(|t| !t.starts_with("dmc/") && crate::env::task_names().contains(&t.as_str()))
            .map(String::as_str)
            .collect();
        if !no_camera.is_empty() {
            self.error(
                &at,
                format!(
                    "obs: Pixels is for dmc/ tasks only, not {} (use obs: Proprio)",
                    no_camera
                        .iter()
                        .map(|t| format!("`{t}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            );
        }
    }

    fn model(&mut self, m: &ModelSection) -> Option<ModelChoice> {
        let at = root().field("model");
        let Some(mut config) = ModelChoice::preset(&m.preset) else {
            self.error(
                &at.field("preset"),
                format!(
                    "unknown model preset \"{}\"{} (the presets: {})",
                    m.preset,
                    messages::did_you_mean(&m.preset, &PRESETS),
                    PRESETS.map(|p| format!("\"{p}\"")).join(", ")
                ),
            );
            return None;
        };
        let wrong = m.apply(&mut config.config);
        let ok = wrong.is_empty();
        for (name, message) in wrong {
            self.error(&at.field(name), message);
        }
        ok.then_some(config)
    }

    /// The training settings' ranges (the same for every run).
    fn check_train(&mut self, t: &TrainSection) {
        let at = root().field("train");
        let range = |checker: &mut Self, field: &str, value: u64, min: u64, max: u64| {
            if value < min || value > max {
                checker.error(
                    &at.field(field),
                    format!("train.{field} is {value}: it must be from {min} to {max}"),
                );
            }
        };
        range(self, "env_steps", t.env_steps, 1, 1_000_000_000);
        range(self, "envs", t.envs as u64, 1, 1024);
        range(self, "batch", t.batch as u64, 1, 4096);
        range(self, "seq_len", t.seq_len as u64, 2, 4096);
        if let Some(repeat) = t.action_repeat {
            range(self, "action_repeat", repeat as u64, 1, 1000);
        }
        if !(t.train_ratio.is_finite() && t.train_ratio > 0.0) {
            self.error(
                &at.field("train_ratio"),
                format!("train.train_ratio is {}: it must be a positive number", t.train_ratio),
            );
        }
        if t.prefill > t.env_steps {
            self.error(
                &at.field("prefill"),
                format!(
                    "train.prefill ({}) is larger than train.env_steps ({}): no step would be trained",
                    t.prefill, t.env_steps
                ),
            );
        }
        if let Some(max) = t.max_delay
            && max > MAX_DELAY
        {
            self.error(
                &at.field("max_delay"),
                format!("train.max_delay {max} is out of range: delays are at most {MAX_DELAY} agent steps"),
            );
        }
    }

    /// An explicit `train.max_delay` must cover every delay Extended runs at.
    fn max_delay(&mut self, t: &TrainSection, strategies: &[Strategy], delays: &[(DelaySpec, usize)]) {
        let Some(max) = t.max_delay else {
            return;
        };
        if !strategies.iter().any(|s| s.actor_reads_pending()) {
            return;
        }
        if let Some((delay, largest)) = delays.iter().find(|(_, m)| *m > max) {
            let label = delay_label(delay);
            let reach = if label == largest.to_string() {
                String::new()
            } else {
                format!(" (up to {largest})")
            };
            self.error(
                &root().field("train").field("max_delay"),
                format!(
                    "train.max_delay {max} is smaller than delay `{label}`{reach}: \
                     Extended's actor pads its pending actions to max_delay"
                ),
            );
        }
    }

    fn eval_section(&mut self, e: &EvalSection) -> EvalConfig {
        if e.episodes == 0 {
            self.error(
                &root().field("eval").field("episodes"),
                "eval.episodes must be at least 1",
            );
        }
        EvalConfig {
            episodes: e.episodes,
            every: e.every,
            mode: e.mode,
        }
    }
}

/// The training settings of a run on `task` whose delay reaches `max_delay`.
fn train_config(t: &TrainSection, task: &str, max_delay: usize) -> TrainConfig {
    TrainConfig {
        env_steps: t.env_steps,
        train_ratio: t.train_ratio,
        envs: t.envs,
        batch: t.batch,
        seq_len: t.seq_len,
        prefill: t.prefill,
        action_repeat: t.action_repeat.unwrap_or(if task.starts_with("dmc/") { 2 } else { 1 }),
        checkpoint_every: t.checkpoint_every,
        max_delay: t.max_delay.unwrap_or(max_delay),
    }
}

fn train_job(
    task: &str,
    strategy: Strategy,
    delay: &DelaySpec,
    obs: Obs,
    model: ModelChoice,
    train: TrainConfig,
) -> TrainJob {
    TrainJob {
        task: task.to_string(),
        strategy,
        train_delay: strategy.train_delay(delay),
        obs,
        model,
        train,
    }
}

/// Names become directory names: letters, digits, `.`, `_`, `-`.
fn check_name(name: &str) -> Result<(), &'static str> {
    if name.is_empty() {
        return Err("is empty");
    }
    if name.starts_with('.') {
        return Err("must not start with `.`");
    }
    if name.len() > 100 {
        return Err("is too long (at most 100 characters)");
    }
    if !name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)) {
        return Err("names a directory: use only letters, digits, `.`, `_` and `-`");
    }
    Ok(())
}

fn check_histogram_file(path: &Path) -> Result<(), String> {
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err("not a file".into());
    }
    if meta.len() > MAX_HISTOGRAM_BYTES {
        return Err(format!(
            "the file is {} bytes; at most {MAX_HISTOGRAM_BYTES}",
            meta.len()
        ));
    }
    Ok(())
}

fn index_width(total: usize) -> usize {
    total.saturating_sub(1).to_string().len().max(4)
}
