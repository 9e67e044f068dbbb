//! `cargo bench --bench env_step`: per-step cost of every MuJoCo task
//! against raw mj_step x substeps, measured in the same run.
fn main() {
    // cargo bench passes --bench; any other argument names tasks to measure.
    let tasks: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let rows = if tasks.is_empty() {
        delaylab::bench::all_env_step_costs(20_000, 5)
    } else {
        tasks
            .iter()
            .filter_map(|t| delaylab::bench::env_step_cost(t, 20_000, 5).transpose())
            .collect()
    };
    match rows {
        Ok(rows) => print!("{}", delaylab::bench::format_env_step_costs(&rows)),
        Err(e) => {
            eprintln!("env_step bench: {e}");
            std::process::exit(1);
        }
    }
}
