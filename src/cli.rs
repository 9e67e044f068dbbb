//! The command line (clap).

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use delaylab::env::MaskMode;

#[derive(Debug, Parser)]
#[command(
    name = "delaylab",
    // The version and the commit (as checkpoints record the build).
    version = concat!(env!("CARGO_PKG_VERSION"), " (", env!("DELAYLAB_COMMIT"), ")"),
    about = "Reinforcement learning from delayed observations with world models",
    long_about = "delaylab studies reinforcement learning when observations arrive late: \
                  MuJoCo tasks (Gymnasium and the DeepMind Control Suite) and toy tasks, \
                  observation delay, world-model agents with the paper's four delay strategies, and model-free baselines."
)]
pub struct Cli {
    /// Without a command: the interactive screen (TUI).
    #[command(subcommand)]
    pub command: Option<CliCommand>,
    /// The TUI loads this checkpoint (a run directory or its checkpoint/) at the start.
    #[arg(long, value_name = "DIR")]
    pub checkpoint: Option<PathBuf>,
    /// The TUI's device: flex (default), ndarray, cuda or wgpu.
    #[arg(long, default_value = "flex")]
    pub device: String,
}

#[derive(Debug, Subcommand)]
pub enum CliCommand {
    /// Inspect and drive the environments.
    #[command(subcommand)]
    Env(EnvCommand),
    /// Benchmarks that print figures.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Scenario files (RON): check one and list its runs, or start from a template.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Train the runs of a scenario file, or continue a stopped run. Ctrl-C
    /// stops after saving a checkpoint.
    Train(TrainArgs),
    /// Evaluate trained checkpoints: one with --checkpoint, or the grid of an
    /// Eval scenario file. Prints a table and writes CSV and JSON.
    Eval(EvalArgs),
    /// Run a study's training runs (or a subset: --run-index, --shard), a
    /// few at a time; finished runs are skipped and interrupted ones resume
    /// from their checkpoints.
    Study(StudyArgs),
    /// The command language at a prompt (history, Tab completion); with a
    /// pipe or file on standard input it runs the lines as a script and
    /// exits non-zero at the first failed command.
    Repl {
        /// flex (default), ndarray, cuda or wgpu.
        #[arg(long, default_value = "flex")]
        device: String,
    },
    /// Gather finished runs into the paper's tables (raw, normalised, and
    /// Welch's tests against Extended) and figures (learning curves per
    /// delay, return against delay as grouped bars, return against the
    /// masked fraction), as Markdown, CSV, SVG and PNG.
    Report {
        /// Run directories, or folders holding them (searched recursively).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the report goes.
        #[arg(long, default_value = "report")]
        out: PathBuf,
        /// Random-policy episodes per task for the normalisation.
        #[arg(long, default_value_t = 10)]
        random_episodes: usize,
        /// Report runs of one study trained with other settings than its
        /// first run (beyond the grid's axes) in the same cells, under a
        /// warning that names them, instead of refusing.
        #[arg(long)]
        accept_mixed: bool,
    },
    /// Print the shell's completion script for delaylab, made from these
    /// same definitions: `delaylab completions bash > ~/.local/share/bash-completion/completions/delaylab`
    /// (zsh: a file `_delaylab` on $fpath; fish: ~/.config/fish/completions/delaylab.fish).
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

#[derive(Debug, Args)]
pub struct StudyArgs {
    /// The scenario file (RON): a Study (or a Train) file.
    pub scenario: PathBuf,
    /// Run only run I (as `delaylab scenario check` numbers them).
    #[arg(help_heading = "Which runs", long, value_name = "I", conflicts_with = "shard")]
    pub run_index: Option<usize>,
    /// Run shard I of N: the runs whose index is I modulo N (I from 0), for
    /// job arrays.
    #[arg(help_heading = "Which runs", long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Run the run whose index the job array gives this task:
    /// SLURM_ARRAY_TASK_ID, JOB_COMPLETION_INDEX (Kubernetes Indexed Jobs)
    /// or AWS_BATCH_JOB_ARRAY_INDEX, the first that is set.
    #[arg(help_heading = "Which runs", long, conflicts_with_all = ["run_index", "shard"])]
    pub from_array: bool,
    /// Print every run's state (finished, running where and how far,
    /// interrupted, failed with its error, changed, not started), read from
    /// the run folders alone, and train nothing.
    #[arg(help_heading = "Their state (--status)", long, conflicts_with_all = ["dry_run", "child"])]
    pub status: bool,
    /// Print a SLURM batch script that trains the study as a job array, one
    /// task per run (`sbatch` it as it is), and train nothing.
    #[arg(help_heading = "Cluster scripts (--sbatch, --kubernetes)", long, conflicts_with_all = ["status", "dry_run", "child", "from_array", "run_index", "shard"])]
    pub sbatch: bool,
    /// Print a Kubernetes Indexed Job manifest that trains the study, one
    /// completion index per run, in containers of IMAGE (with delaylab on
    /// its PATH, and the scenario and the runs folder's volume at the same
    /// paths as here), and train nothing. Takes --cpus, --mem, --gpus and
    /// --max-parallel as --sbatch does.
    #[arg(help_heading = "Cluster scripts (--sbatch, --kubernetes)", long, value_name = "IMAGE", conflicts_with_all = ["sbatch", "status", "dry_run", "child", "from_array", "run_index", "shard"])]
    pub kubernetes: Option<String>,
    /// --sbatch: CPU cores per task (each run's thread count).
    #[arg(help_heading = "Cluster scripts (--sbatch, --kubernetes)", long, default_value_t = 2)]
    pub cpus: usize,
    /// --sbatch: memory per task, as SLURM writes it (8G, 16000M; for
    /// --kubernetes the G becomes Gi).
    #[arg(
        help_heading = "Cluster scripts (--sbatch, --kubernetes)",
        long,
        default_value = "8G"
    )]
    pub mem: String,
    /// --sbatch: time limit per task, as SLURM writes it (D-HH:MM:SS).
    #[arg(
        help_heading = "Cluster scripts (--sbatch, --kubernetes)",
        long,
        default_value = "1-00:00:00",
        requires = "sbatch"
    )]
    pub time: String,
    /// --sbatch: GPUs per task (then pass --device cuda or wgpu too).
    #[arg(help_heading = "Cluster scripts (--sbatch, --kubernetes)", long)]
    pub gpus: Option<usize>,
    /// --sbatch: the partition to submit to.
    #[arg(help_heading = "Cluster scripts (--sbatch, --kubernetes)", long, requires = "sbatch")]
    pub partition: Option<String>,
    /// --sbatch: at most this many tasks at once (the array's %K).
    #[arg(help_heading = "Cluster scripts (--sbatch, --kubernetes)", long)]
    pub max_parallel: Option<usize>,
    /// The format of --status: a table, or one JSON object per line and run.
    #[arg(help_heading = "Their state (--status)", long, value_enum, default_value_t = ListFormat::Table, requires = "status")]
    pub format: ListFormat,
    /// Runs trained at the same time. With more than one, each run trains
    /// in its own process (so each is reproducible on its own) with an
    /// equal share of the cores, unless RAYON_NUM_THREADS says otherwise.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// flex (default), ndarray, cuda or wgpu.
    #[arg(long, default_value = "flex")]
    pub device: String,
    /// Do not save replay buffers with checkpoints.
    #[arg(long)]
    pub no_replay: bool,
    /// List what would run, and what is finished, without training.
    #[arg(long)]
    pub dry_run: bool,
    /// Count a run whose checkpoint was trained with other settings than
    /// the scenario's now (a budget, model or delay edited since) as its
    /// checkpoint stands, instead of refusing it.
    #[arg(long)]
    pub accept_changed: bool,
    /// For every finished run of the selection, delete what only further
    /// training reads (the replay and the optimisers' state), keeping
    /// meta.ron, the networks and the logs: runs small enough to keep in
    /// version control or share (scripts/keep-runs). Trains nothing; a run
    /// not finished, or being trained, is left as it is.
    #[arg(help_heading = "Keeping finished runs small (--slim)", long, conflicts_with_all = ["status", "sbatch", "kubernetes", "dry_run", "child"])]
    pub slim: bool,
    /// With --slim: the networks go too, leaving meta.ron and the logs,
    /// enough for `delaylab report` and --status but not for evaluating.
    #[arg(help_heading = "Keeping finished runs small (--slim)", long, requires = "slim")]
    pub drop_weights: bool,
    /// Internal: train the one run of --run-index as a child of a parallel
    /// study, reporting progress as lines on standard output and stopping
    /// when standard input closes.
    #[arg(long, hide = true, requires = "run_index")]
    pub child: bool,
    /// Internal: the CRC-32 of the scenario file as the parent study read
    /// it; a child refuses a file edited since.
    #[arg(long, hide = true, requires = "child")]
    pub scenario_crc: Option<u32>,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// An Eval scenario file (RON).
    #[arg(required_unless_present = "checkpoint", conflicts_with = "checkpoint")]
    pub scenario: Option<PathBuf>,
    /// The checkpoint directory (a run's `checkpoint/`, or the run directory).
    #[arg(long, value_name = "DIR")]
    pub checkpoint: Option<PathBuf>,
    /// The delays to evaluate at, separated by commas, one evaluation each:
    /// D, A-B (every delay from A to B), A-B/S (in steps of S),
    /// uniform:MIN-MAX, weights:D=W,D=W,..., hist:FILE, or a scenario's form
    /// such as Uniform(min: 0, max: 10). Default: the delay the checkpoint
    /// was evaluated at in training.
    #[arg(long, value_name = "DELAYS", conflicts_with_all = ["delay_dist", "scenario"])]
    pub delay: Option<String>,
    /// The older name of --delay for one random delay.
    #[arg(long, value_name = "SPEC", hide = true, conflicts_with = "scenario")]
    pub delay_dist: Option<String>,
    /// extended, memoryless, latent, agnostic, sac, sac-augmented or dcac (default: the checkpoint's own; one its networks allow).
    #[arg(long)]
    pub strategy: Option<String>,
    /// Episodes, played in parallel.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// How actions are chosen: sample from the policy (the paper's code does)
    /// or take its mean.
    #[arg(long, value_enum, default_value_t = ActModeArg::Sample)]
    pub mode: ActModeArg,
    /// Seed of the evaluation episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// flex (default), ndarray, cuda or wgpu.
    #[arg(long, default_value = "flex")]
    pub device: String,
    /// Where the CSV and JSON go (default: beside the checkpoint, or the
    /// scenario's output folder).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ActModeArg {
    Sample,
    Mean,
}

impl From<ActModeArg> for delaylab::acting::ActMode {
    fn from(mode: ActModeArg) -> Self {
        match mode {
            ActModeArg::Sample => delaylab::acting::ActMode::Sample,
            ActModeArg::Mean => delaylab::acting::ActMode::Mean,
        }
    }
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// The scenario file (RON): a Train file, or a Study file whose runs are
    /// trained one after another.
    #[arg(required_unless_present = "resume", conflicts_with = "resume")]
    pub scenario: Option<PathBuf>,
    /// Continue the run in DIR (a run directory) from its checkpoint.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// Train only run I of the scenario (numbered as `delaylab scenario check` lists them).
    #[arg(long, value_name = "I")]
    pub run_index: Option<usize>,
    /// Where the networks compute: flex (default), ndarray, cuda or wgpu
    /// (the other three need a build with the feature of that name).
    #[arg(long, default_value = "flex")]
    pub device: String,
    /// Do not save the replay buffer with checkpoints: they get smaller, and
    /// a resumed run collects random experience again first.
    #[arg(long)]
    pub no_replay: bool,
    /// With --resume: leave the checkpoint's replay buffer unread and
    /// collect random experience again first (after a stop on non-finite
    /// values, whose updates would otherwise repeat on the same data).
    #[arg(long, requires = "resume")]
    pub fresh_replay: bool,
    /// No progress bar: one line per evaluation and checkpoint instead.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// Validate a scenario file and print its expanded list of runs, numbered
    /// in the order --run-index and --shard use.
    Check {
        /// The scenario file (RON).
        file: PathBuf,
        #[arg(long, value_enum, default_value_t = ListFormat::Table)]
        format: ListFormat,
    },
    /// Print an annotated template with every field and its default.
    New {
        #[arg(value_enum, default_value_t = delaylab::scenario::ScenarioKind::Study)]
        kind: delaylab::scenario::ScenarioKind,
    },
}

#[derive(Debug, Subcommand)]
pub enum EnvCommand {
    /// Every task with its observation and action dimensions, action bounds,
    /// control period and episode limit.
    List {
        #[arg(long, value_enum, default_value_t = ListFormat::Table)]
        format: ListFormat,
    },
    /// Run one episode of a task with random actions or actions from a file,
    /// printing every step.
    Rollout(Box<RolloutArgs>),
    /// A short demonstration: one random-action episode of every task.
    Demo,
    /// The paper's hardness example: a three-state MDP where one step of
    /// delay can make the optimal value arbitrarily worse; its values
    /// undelayed and delayed (value iteration), against the paper's closed
    /// forms, for a grid of gamma and delta or the values given.
    Hardness {
        /// Discount factor, in [0, 1) (default: 0.9, 0.95 and 0.99).
        #[arg(long)]
        gamma: Option<f64>,
        /// The MDP's stochasticity, in [0, 1/2] (default: 0 to 0.5).
        #[arg(long)]
        delta: Option<f64>,
        /// Observation delay of the delayed value, in steps (0 to 8).
        #[arg(long, default_value_t = 1)]
        delay: usize,
    },
}

#[derive(Debug, Args)]
pub struct RolloutArgs {
    /// Task name, e.g. gym/HalfCheetah-v4 (see `delaylab env list`).
    #[arg(long)]
    pub task: String,
    /// Seed of the task's reset and of the random actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Take N uniformly random actions (default: until the episode ends).
    #[arg(long, value_name = "N", conflicts_with = "actions")]
    pub random: Option<usize>,
    /// Take the actions of a JSON Lines file: one JSON array of numbers per
    /// line, one action per control step (per agent step with --action-repeat).
    #[arg(long, value_name = "FILE")]
    pub actions: Option<PathBuf>,
    /// Start from this state (JSON {"qpos": [...], "qvel": [...]}), written
    /// after the task's own reset, with forward kinematics recomputed.
    #[arg(long, value_name = "FILE")]
    pub init_state: Option<PathBuf>,
    /// Repeat each action K control steps, summing the rewards.
    #[arg(long, value_name = "K")]
    pub action_repeat: Option<usize>,
    /// Task parameter, e.g. --param delta=0.4 for toy/hardness-mdp.
    #[arg(long = "param", value_name = "NAME=VALUE", value_parser = parse_param)]
    pub params: Vec<(String, f64)>,
    /// Keep stepping after the episode ends (as the references' raw
    /// environments allow) instead of stopping there. Not with a delay.
    #[arg(long, conflicts_with_all = ["delay", "delay_dist"])]
    pub past_end: bool,
    /// Observations arrive late: D steps (0 = undelayed, shown with the
    /// delay fields; the first D actions are random, as in the paper), or a
    /// random delay per observation: uniform:MIN-MAX, weights:D=W,D=W,...,
    /// hist:FILE (lines of `delay count`) or a scenario's form such as
    /// Uniform(min: 0, max: 10). Observations arrive in order.
    #[arg(long, value_name = "DELAY")]
    pub delay: Option<String>,
    /// The older name of --delay for a random delay.
    #[arg(long, value_name = "SPEC", hide = true, conflicts_with = "delay")]
    pub delay_dist: Option<String>,
    /// Remove a fraction RHO of the velocity components from the
    /// observation (the paper's partial-observability study).
    #[arg(long, value_name = "RHO")]
    pub mask_velocities: Option<f64>,
    /// Drop the masked components or set them to zero.
    #[arg(long, value_enum, default_value_t = MaskMode::Drop, requires = "mask_velocities")]
    pub mask_mode: MaskMode,
    /// Seed of the permutation that chooses the masked components.
    #[arg(long, default_value_t = 0, requires = "mask_velocities")]
    pub mask_seed: u64,
    /// What the task shows: its observation vector, or pictures from its
    /// camera 0 as a pixel agent sees them (dmc/ tasks; the printed
    /// observation is then empty).
    #[arg(long, value_enum, default_value_t = ObsKind::Proprio, conflicts_with = "mask_velocities")]
    pub obs: ObsKind,
    /// Picture size with --obs pixels: N x N.
    #[arg(long, value_name = "N", default_value_t = 64)]
    pub size: usize,
    /// With --obs pixels: `fast` (shadows and multisampling off) or `full`
    /// (dm_control's default rendering, as the paper's agents saw it).
    #[arg(long, value_name = "fast|full", default_value = "fast")]
    pub quality: delaylab::env::RenderQuality,
    /// With --obs pixels, write each step's picture (in a delayed rollout the
    /// one the agent sees) to DIR/t00012.png.
    #[arg(long, value_name = "DIR")]
    pub save_frames: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = RolloutFormat::Table)]
    pub format: RolloutFormat,
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Seconds per training update (world model, actor, critic) on random
    /// data of HalfCheetah's shapes, per preset and device.
    Update {
        #[arg(long, value_delimiter = ',', default_values_t = [String::from("tiny"), String::from("small")])]
        presets: Vec<String>,
        /// Devices to time (default: flex, and ndarray when built with that feature).
        #[arg(long, value_delimiter = ',', default_values_t = cpu_devices())]
        devices: Vec<String>,
        /// The kind of agent: `dreamer` (the world model and its behaviour)
        /// or `sac` (the model-free baselines' update, on `--task`'s shapes).
        #[arg(long, default_value = "dreamer", value_name = "dreamer|sac")]
        learner: String,
        /// The task whose observation and action sizes SAC's networks take
        /// (`--learner sac`; Stable-Baselines3's anchor is Pendulum-v1).
        #[arg(long, default_value = "toy/pendulum", value_name = "TASK")]
        task: String,
        /// Sequences per batch (dreamer, default 16), or transitions (sac,
        /// default 256).
        #[arg(long)]
        batch: Option<usize>,
        #[arg(long, default_value_t = 64)]
        seq_len: usize,
        /// Imagination horizon (15 in the paper; Extended at d = 5 imagines 20).
        #[arg(long, default_value_t = 15)]
        horizon: usize,
        /// Timed updates after the first (warm-up) one; the median is shown
        /// (default: 3 for dreamer, 200 for sac).
        #[arg(long)]
        updates: Option<usize>,
        /// Set every width (GRU state, hidden layers, vector encoder and
        /// decoder) to N units (the reference's "128" model is `--presets
        /// small --width 128`); for sac, the hidden layers' width (256).
        #[arg(long, value_name = "N")]
        width: Option<usize>,
        /// Imagination starts: `all` (batch x seq_len, the paper's) or a
        /// number (default: the preset's).
        #[arg(long, value_name = "all|N")]
        starts: Option<String>,
        /// The reward and critic heads' two-hot bins (default: the
        /// preset's, DreamerV3's 255).
        #[arg(long, value_name = "N")]
        bins: Option<usize>,
        /// The strategy trained (Extended and Memoryless imagine
        /// horizon + delay steps; the reference's figures are Extended at d = 5).
        #[arg(long, default_value = "agnostic")]
        strategy: String,
        /// The constant training delay.
        #[arg(long, default_value_t = 0)]
        delay: usize,
        /// Pictures of N x N pixels instead of HalfCheetah's vector (the
        /// image encoder and decoder; the paper's DMC vision uses 64).
        #[arg(long, value_name = "N")]
        pixels: Option<usize>,
        /// The image encoder's first channel count (default: the preset's).
        #[arg(long, value_name = "N", requires = "pixels")]
        cnn_depth: Option<usize>,
        /// Parts an update splits its work into (the world model's sequences,
        /// the imagination starts), one thread each; a list times each in
        /// the same run (default: the device's, one per CPU thread).
        #[arg(long, value_delimiter = ',', value_name = "N,...")]
        parts: Vec<usize>,
        /// The size N of the N x N matrix product whose throughput (GFLOP/s,
        /// on the same device and threads, before each configuration) the
        /// update's is compared with.
        #[arg(long, default_value_t = 1024, value_name = "N")]
        gemm_size: usize,
        /// A table, or one JSON object per line and configuration.
        #[arg(long, value_enum, default_value_t = ListFormat::Table)]
        format: ListFormat,
    },
    /// Frames per second of offscreen rendering (EGL; Mesa's software
    /// renderer on a machine without a GPU) for every DMC task.
    Render {
        /// Only these tasks (default: every dmc/ task).
        tasks: Vec<String>,
        /// Picture size, N x N.
        #[arg(long, default_value_t = 64)]
        size: usize,
        /// Frames timed per task (after 10 warm-up frames).
        #[arg(long, default_value_t = 300)]
        frames: usize,
    },
    /// Seconds per policy step (acting for a batch of environments) by
    /// strategy, delay and batch size.
    Act {
        #[arg(long, value_delimiter = ',', default_values_t = [String::from("tiny"), String::from("small")])]
        presets: Vec<String>,
        #[arg(long, value_delimiter = ',', default_values_t = [1, 4, 16])]
        batches: Vec<usize>,
        /// The delays, separated by commas (`--delays` is the older name).
        #[arg(long = "delay", alias = "delays", value_name = "DELAYS", value_delimiter = ',', default_values_t = [2, 5, 10, 20])]
        delays: Vec<usize>,
        /// Policy steps timed per case (after 5 warm-up steps).
        #[arg(long, default_value_t = 50)]
        steps: usize,
        /// Set every width (GRU state, hidden layers, vector encoder and
        /// decoder) to N units.
        #[arg(long, value_name = "N")]
        width: Option<usize>,
        #[arg(long, default_value = "flex")]
        device: String,
    },
    /// What the delayed-environment wrapper adds per step, at several
    /// delays, on a cheap task so that the wrapper's cost shows.
    Delay {
        #[arg(long, default_value = "toy/pendulum")]
        task: String,
        /// The delays, separated by commas (`--delays` is the older name).
        #[arg(long = "delay", alias = "delays", value_name = "DELAYS", value_delimiter = ',', default_values_t = [0, 5, 20])]
        delays: Vec<usize>,
        #[arg(long, default_value_t = 200_000)]
        steps: usize,
        #[arg(long, default_value_t = 5)]
        rounds: usize,
    },
    /// Per-step cost of every MuJoCo task against raw mj_step x substeps,
    /// measured in the same run.
    Env {
        /// Only these tasks (default: every MuJoCo task).
        tasks: Vec<String>,
        /// Control steps per measurement.
        #[arg(long, default_value_t = 20_000)]
        steps: usize,
        /// Measurements per task; the fastest is kept.
        #[arg(long, default_value_t = 5)]
        rounds: usize,
        #[arg(long, value_enum, default_value_t = ListFormat::Table)]
        format: ListFormat,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ListFormat {
    Table,
    Json,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ObsKind {
    Proprio,
    Pixels,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RolloutFormat {
    Table,
    Jsonl,
}

fn parse_param(text: &str) -> Result<(String, f64), String> {
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("expected NAME=VALUE, got `{text}`"))?;
    let value: f64 = value
        .trim()
        .parse()
        .map_err(|_| format!("`{value}` is not a number (in `{text}`)"))?;
    if !value.is_finite() {
        return Err(format!("`{text}`: the value must be finite"));
    }
    Ok((name.trim().to_string(), value))
}

/// The CPU devices this build has: flex, and ndarray with its feature.
fn cpu_devices() -> Vec<String> {
    let mut devices = vec![String::from("flex")];
    if cfg!(feature = "ndarray") {
        devices.push(String::from("ndarray"));
    }
    devices
}
