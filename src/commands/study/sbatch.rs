//! `delaylab study FILE --sbatch`: a SLURM batch script that trains the
//! study as a job array, one task per run (and `--kubernetes IMAGE`: the
//! same as a Kubernetes Indexed Job). Each task runs
//! `delaylab study FILE --from-array`, which picks its run by
//! SLURM_ARRAY_TASK_ID; the run folder's lock keeps two tasks (or two
//! arrays) from training one run at once, and a task whose run is finished
//! or held by another exits at once saying so. The logs go under the
//! study's folder, `OUT_DIR/NAME/slurm/JOB_TASK.{out,err}` (created now:
//! SLURM does not create them).

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use delaylab::scenario::Scenario;

use crate::cli::StudyArgs;

/// `text` quoted for a POSIX shell.
fn shell_quote(text: &str) -> String {
    if !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,".contains(c))
    {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', "'\\''"))
    }
}

/// The script for `scenario` (read from `args.scenario`) with `args`'s
/// resources; `binary` and `cwd` are where the tasks find delaylab and the
/// scenario's relative paths.
pub fn script(scenario: &Scenario, args: &StudyArgs, binary: &Path, cwd: &Path, logs: &Path) -> anyhow::Result<String> {
    let runs = scenario.runs.len();
    anyhow::ensure!(runs > 0, "the study has no runs");
    anyhow::ensure!(args.cpus > 0, "--cpus must be at least 1");
    let cap = match args.max_parallel {
        Some(0) => anyhow::bail!("--max-parallel must be at least 1"),
        Some(k) => format!("%{k}"),
        None => String::new(),
    };
    let scenario_path = std::path::absolute(&args.scenario).context("the scenario's path")?;
    // A `#SBATCH` directive ends at a line break, which no quoting can
    // carry: a value with one (or any control character) is refused
    // rather than written into a script bash cannot parse.
    let partition = args.partition.clone().unwrap_or_default();
    for (what, value) in [
        ("the scenario's name", scenario.name.clone()),
        ("--mem", args.mem.clone()),
        ("--time", args.time.clone()),
        ("--partition", partition),
        ("--device", args.device.clone()),
        ("the scenario's path", scenario_path.display().to_string()),
        ("the log folder", logs.display().to_string()),
        ("the current folder", cwd.display().to_string()),
        ("the binary's path", binary.display().to_string()),
    ] {
        anyhow::ensure!(
            !value.chars().any(char::is_control),
            "{what}: {value:?} holds a line break or another control character, which a batch script cannot hold"
        );
    }
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str(&format!("#SBATCH --job-name={}\n", shell_quote(&scenario.name)));
    s.push_str(&format!("#SBATCH --array=0-{}{cap}\n", runs - 1));
    s.push_str("#SBATCH --ntasks=1\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", args.cpus));
    s.push_str(&format!("#SBATCH --mem={}\n", shell_quote(&args.mem)));
    s.push_str(&format!("#SBATCH --time={}\n", shell_quote(&args.time)));
    if let Some(gpus) = args.gpus {
        s.push_str(&format!("#SBATCH --gpus={gpus}\n"));
    }
    if let Some(partition) = &args.partition {
        s.push_str(&format!("#SBATCH --partition={}\n", shell_quote(partition)));
    }
    let logs = logs.display().to_string();
    s.push_str(&format!("#SBATCH --output={}/%A_%a.out\n", shell_quote(&logs)));
    s.push_str(&format!("#SBATCH --error={}/%A_%a.err\n", shell_quote(&logs)));
    s.push_str(&format!(
        "#\n# {runs} runs of {}, one array task each (written by `delaylab study --sbatch`).\n\
         # Submit: sbatch THIS_FILE. Follow: delaylab study {} --status\n\
         # A task whose run is finished, or held by another task, exits at once saying so;\n\
         # a task stopped by SLURM (SIGTERM) saves a checkpoint, and resubmitting resumes it.\n",
        scenario_path.display(),
        shell_quote(&scenario_path.display().to_string())
    ));
    s.push_str("set -euo pipefail\n");
    s.push_str(&format!("cd {}\n", shell_quote(&cwd.display().to_string())));
    s.push_str("export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n");
    s.push_str(&format!(
        "exec {} study {} --from-array --device {}{}\n",
        shell_quote(&binary.display().to_string()),
        shell_quote(&scenario_path.display().to_string()),
        shell_quote(&args.device),
        if args.no_replay { " --no-replay" } else { "" }
    ));
    Ok(s)
}

/// Prints the script, creating the log folder it names.
pub fn print(scenario: &Scenario, args: &StudyArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let study_dir = scenario
        .runs
        .first()
        .and_then(|r| r.dir.parent())
        .context("the study has no runs")?;
    let logs = std::path::absolute(study_dir.join("slurm")).context("the log folder")?;
    std::fs::create_dir_all(&logs).with_context(|| format!("{}: cannot create the log folder", logs.display()))?;
    let binary = std::env::current_exe().context("the delaylab binary's path")?;
    let cwd = std::env::current_dir().context("the current folder")?;
    write!(out, "{}", script(scenario, args, &binary, &cwd, &logs)?)?;
    Ok(())
}

/// `text` as a YAML double-quoted string.
fn yaml_quote(text: &str) -> String {
    serde_json::to_string(text).expect("a string serialises")
}

/// A Kubernetes Indexed Job manifest for `scenario`: one completion index
/// per run (JOB_COMPLETION_INDEX, read by `--from-array`), at most
/// `--max-parallel` pods at once, each with `--cpus`, `--mem` and
/// `--gpus`. The image must have `delaylab` on its PATH, and the pods must
/// see the scenario and the runs folder at the paths they have here (a
/// shared volume mounted the same way).
pub fn kubernetes(scenario: &Scenario, args: &StudyArgs, image: &str, cwd: &Path) -> anyhow::Result<String> {
    let runs = scenario.runs.len();
    anyhow::ensure!(runs > 0, "the study has no runs");
    anyhow::ensure!(args.cpus > 0, "--cpus must be at least 1");
    let parallelism = match args.max_parallel {
        Some(0) => anyhow::bail!("--max-parallel must be at least 1"),
        Some(k) => k.min(runs),
        None => runs,
    };
    let memory = match args.mem.strip_suffix(['G', 'M']) {
        Some(number) if args.mem.ends_with('G') => format!("{number}Gi"),
        Some(number) => format!("{number}Mi"),
        None => args.mem.clone(),
    };
    let scenario_path = std::path::absolute(&args.scenario).context("the scenario's path")?;
    let name: String = scenario
        .name
        .to_lowercase()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let mut command = vec![
        "delaylab".to_string(),
        "study".into(),
        scenario_path.display().to_string(),
        "--from-array".into(),
        "--device".into(),
        args.device.clone(),
    ];
    if args.no_replay {
        command.push("--no-replay".into());
    }
    let command: Vec<String> = command.iter().map(|c| yaml_quote(c)).collect();
    let gpus = args
        .gpus
        .map_or(String::new(), |g| format!("\n              nvidia.com/gpu: {g}"));
    Ok(format!(
        "# {runs} runs of {}, one completion index each (written by `delaylab study --kubernetes`).\n\
         # kubectl apply -f THIS_FILE; follow with: delaylab study {} --status\n\
         # A pod whose run is finished or held by another exits at once saying so; a pod stopped\n\
         # (SIGTERM) saves a checkpoint, and the Job's retry resumes it.\n\
         apiVersion: batch/v1\n\
         kind: Job\n\
         metadata:\n\
         \x20 name: delaylab-{name}\n\
         spec:\n\
         \x20 completionMode: Indexed\n\
         \x20 completions: {runs}\n\
         \x20 parallelism: {parallelism}\n\
         \x20 backoffLimitPerIndex: 2\n\
         \x20 template:\n\
         \x20   spec:\n\
         \x20     restartPolicy: Never\n\
         \x20     containers:\n\
         \x20       - name: run\n\
         \x20         image: {}\n\
         \x20         workingDir: {}\n\
         \x20         command: [{}]\n\
         \x20         env:\n\
         \x20           - name: RAYON_NUM_THREADS\n\
         \x20             value: \"{}\"\n\
         \x20         resources:\n\
         \x20           limits:\n\
         \x20             cpu: \"{}\"\n\
         \x20             memory: {}{gpus}\n",
        scenario_path.display(),
        scenario_path.display(),
        yaml_quote(image),
        yaml_quote(&cwd.display().to_string()),
        command.join(", "),
        args.cpus,
        args.cpus,
        yaml_quote(&memory),
    ))
}

/// Prints the Kubernetes manifest.
pub fn print_kubernetes(
    scenario: &Scenario,
    args: &StudyArgs,
    image: &str,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    let cwd = std::env::current_dir().context("the current folder")?;
    write!(out, "{}", kubernetes(scenario, args, image, &cwd)?)?;
    Ok(())
}
