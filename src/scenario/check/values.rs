//! The rules of each value: tasks, delays, observability, observations,
//! the model, training and evaluation.

use std::path::Path;

use super::*;

impl Checker<'_> {
    pub(super) fn task(&mut self, task: &str, at: &ValuePath) -> bool {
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
    pub(super) fn delays(&mut self, delays: &[DelaySpec]) -> Option<Vec<(DelaySpec, usize)>> {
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
    pub(super) fn delay(&mut self, delay: &DelaySpec, at: &ValuePath) -> Option<(DelaySpec, usize)> {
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
                        "delay weights must be finite and non-negative, with a positive, finite total".to_string()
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

    pub(super) fn observabilities(&mut self, list: &[Observability], tasks: &[String]) {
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

    pub(super) fn observability(&mut self, o: &Observability, at: &ValuePath, tasks: &[String]) {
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
    pub(super) fn velocity_count(&mut self, task: &str) -> Option<usize> {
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

    pub(super) fn seeds(&mut self, seeds: &[u64]) {
        if self.non_empty(seeds, "seeds", "seed") {
            self.unique(seeds, "seeds", |s| format!("seed {s}"));
        }
    }

    pub(super) fn obs(&mut self, obs: &Obs, tasks: &[String], observabilities: &[Observability]) {
        let Obs::Pixels { size, .. } = *obs else {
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

    pub(super) fn model(&mut self, m: &ModelSection) -> Option<ModelChoice> {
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

    pub(super) fn baseline(&mut self, b: &BaselineSection) -> Option<BaselineChoice> {
        let at = root().field("baseline");
        let Some(mut config) = BaselineChoice::preset(&b.preset) else {
            self.error(
                &at.field("preset"),
                format!(
                    "unknown baseline preset \"{}\"{} (the presets: {})",
                    b.preset,
                    messages::did_you_mean(&b.preset, &BASELINE_PRESETS),
                    BASELINE_PRESETS.map(|p| format!("\"{p}\"")).join(", ")
                ),
            );
            return None;
        };
        let wrong = b.apply(&mut config.config);
        let ok = wrong.is_empty();
        for (name, message) in wrong {
            self.error(&at.field(name), message);
        }
        ok.then_some(config)
    }

    /// The model-free baselines read observation vectors: refuses them with
    /// pictures (at `at`, the strategy or the list).
    pub(super) fn strategies_see(&mut self, strategies: &[Strategy], obs: Obs, at: &ValuePath) {
        if obs.frame().is_none() {
            return;
        }
        for strategy in strategies {
            if !strategy.has_world_model() {
                self.error(
                    at,
                    format!(
                        "{strategy:?} learns from observation vectors, and this scenario observes pictures \
                         (`obs: Pixels`): use `obs: Proprio` for it, or a world-model strategy"
                    ),
                );
            }
        }
    }

    /// The training settings' ranges (the same for every run).
    pub(super) fn check_train(&mut self, t: &TrainSection) {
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
        if !(t.train_ratio.is_finite() && t.train_ratio > 0.0 && t.train_ratio <= crate::scenario::MAX_TRAIN_RATIO) {
            self.error(
                &at.field("train_ratio"),
                format!(
                    "train.train_ratio is {:?}: it must be a positive number of at most {}",
                    t.train_ratio,
                    crate::scenario::MAX_TRAIN_RATIO
                ),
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

    /// `eval.episodes`: from 1 to [`crate::scenario::MAX_EVAL_EPISODES`].
    pub(super) fn eval_episodes(&mut self, episodes: usize) {
        let max = crate::scenario::MAX_EVAL_EPISODES;
        if episodes == 0 || episodes > max {
            self.error(
                &root().field("eval").field("episodes"),
                format!("eval.episodes is {episodes}: it must be from 1 to {max}"),
            );
        }
    }

    /// A world model learns from sequences of `seq_len` steps of one
    /// environment: a run whose environments never take that many steps
    /// would never make an update.
    pub(super) fn sequences_fit(&mut self, t: &TrainSection, strategies: &[Strategy]) {
        // A prefill beyond the budget is refused already (no step trains).
        if !strategies.iter().any(|s| s.has_world_model()) || t.envs == 0 || t.prefill > t.env_steps {
            return;
        }
        let per_env = t.env_steps / t.envs as u64;
        if per_env < t.seq_len as u64 {
            self.error(
                &root().field("train").field("seq_len"),
                format!(
                    "train.seq_len is {}, but each of the {} environments takes only {per_env} steps \
                     (env_steps {} / envs {}): the replay would never hold a whole sequence, so no update would run",
                    t.seq_len, t.envs, t.env_steps, t.envs
                ),
            );
        }
    }

    /// An explicit `train.max_delay` must cover every delay Extended runs at.
    /// DC/AC trains only where every observation arrives at least one step
    /// late (`crate::learner::dcac`): refuses delays that can be 0 (at
    /// `at`, the delay or the list of delays).
    pub(super) fn dcac_delays(&mut self, strategies: &[Strategy], delays: &[(DelaySpec, usize)], at: &ValuePath) {
        if !strategies.contains(&Strategy::DcAc) {
            return;
        }
        for (delay, _) in delays {
            if delay.min_delay() == 0 {
                self.error(
                    at,
                    format!(
                        "DcAc trains only under delay: its value targets need every observation at least one step late, \
                         and delay `{}` can be 0 (use SacAugmented there, or a delay of at least 1)",
                        delay_label(delay)
                    ),
                );
            }
        }
    }

    pub(super) fn max_delay(&mut self, t: &TrainSection, strategies: &[Strategy], delays: &[(DelaySpec, usize)]) {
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

    pub(super) fn eval_section(&mut self, e: &EvalSection) -> EvalConfig {
        self.eval_episodes(e.episodes);
        EvalConfig {
            episodes: e.episodes,
            every: e.every,
            mode: e.mode,
        }
    }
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
