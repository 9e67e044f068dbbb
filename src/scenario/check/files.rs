//! The three kinds of scenario file, checked and expanded into runs.

use super::*;

impl Checker<'_> {
    pub(super) fn train_file(&mut self, f: &TrainFile) -> Option<Scenario> {
        let name = self.name(&f.name);
        let out = self.out_dir(&f.out_dir).join(&name);
        let tasks = std::slice::from_ref(&f.task);
        self.task(&f.task, &root().field("task"));
        let delay = self.delay(&f.delay, &root().field("delay"));
        self.observability(&f.observability, &root().field("observability"), tasks);
        self.obs(&f.obs, tasks, std::slice::from_ref(&f.observability));
        let model = self.model(&f.model);
        let baseline = self.baseline(&f.baseline);
        self.strategies_see(&[f.strategy], f.obs, &root().field("strategy"));
        let eval = self.eval_section(&f.eval);
        self.check_train(&f.train);
        if let Some(delay) = &delay {
            self.max_delay(&f.train, &[f.strategy], std::slice::from_ref(delay));
            self.sequences_fit(&f.train, &[f.strategy]);
            self.dcac_delays(&[f.strategy], std::slice::from_ref(delay), &root().field("delay"));
        }
        let ((delay, max), model, baseline) = (delay?, model?, baseline?);
        if !self.problems.is_empty() {
            return None;
        }
        let job = train_job(
            &f.task,
            f.strategy,
            &delay,
            f.obs,
            model,
            baseline,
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

    pub(super) fn study_file(&mut self, f: &StudyFile) -> Option<Scenario> {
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
        let baseline = self.baseline(&f.baseline);
        self.strategies_see(&f.strategies, f.obs, &root().field("strategies"));
        let eval = self.eval_section(&f.eval);
        self.check_train(&f.train);
        if let Some(delays) = &delays {
            self.max_delay(&f.train, &f.strategies, delays);
            self.sequences_fit(&f.train, &f.strategies);
            self.dcac_delays(&f.strategies, delays, &root().field("delays"));
        }
        let axes = grid_axes([
            ("tasks", f.tasks.len()),
            ("strategies", f.strategies.len()),
            ("delays", f.delays.len()),
            ("observability", f.observability.len()),
            ("seeds", f.seeds.len()),
        ]);
        let total = self.total(&axes)?;
        let (delays, model, baseline) = (delays?, model?, baseline?);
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
                            let (model, baseline) = (model.clone(), baseline.clone());
                            let job = train_job(task, strategy, delay, f.obs, model, baseline, train);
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

    pub(super) fn eval_file(&mut self, f: &EvalFile) -> Option<Scenario> {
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
        self.eval_episodes(f.eval.episodes);
        let eval = EvalConfig {
            episodes: f.eval.episodes,
            every: 0,
            mode: f.eval.mode,
        };
        let axes = grid_axes([
            ("checkpoints", f.checkpoints.len()),
            ("strategies", strategies.len()),
            ("delays", f.delays.len()),
            ("observability", f.observability.len()),
            ("seeds", f.seeds.len()),
        ]);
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
    baseline: BaselineChoice,
    mut train: TrainConfig,
) -> TrainJob {
    // The baselines' own batch and ratio, where the file gives them.
    if Strategy::BASELINES.contains(&strategy) {
        train.batch = baseline.config.batch.unwrap_or(train.batch);
        train.train_ratio = baseline.config.train_ratio.unwrap_or(train.train_ratio);
    }
    TrainJob {
        task: task.to_string(),
        strategy,
        train_delay: strategy.train_delay(delay),
        obs,
        model,
        baseline,
        train,
    }
}

/// The axes of a grid, in the order its runs are numbered (the last varies
/// fastest).
fn grid_axes<const N: usize>(axes: [(&'static str, usize); N]) -> Vec<Axis> {
    axes.into_iter().map(|(name, len)| Axis { name, len }).collect()
}
