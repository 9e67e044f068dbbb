//! `delaylab study FILE --slim`: the finished runs of a study made small
//! enough to keep in version control or share. A finished run trains no
//! more, so its replay and its optimisers' state are dropped; `meta.ron`
//! (every evaluation, what `delaylab report` and `--status` read), the
//! logs and, unless `--drop-weights`, the networks stay. A run that is not
//! finished, or is being trained, is left as it is.

use std::io::Write;

use delaylab::checkpoint::CHECKPOINT_DIR;
use delaylab::scenario::Run;

use super::status::run_status;

/// Slims every finished run of `selected`, one line per run; the count at
/// the end.
pub fn run(selected: &[&Run], keep_weights: bool, out: &mut impl Write) -> anyhow::Result<()> {
    let (mut slimmed, mut left, mut freed) = (0usize, 0usize, 0u64);
    for run in selected {
        let status = run_status(run);
        if status.state != "finished" {
            left += 1;
            let detail = if status.detail.is_empty() {
                String::new()
            } else {
                format!(", {}", status.detail)
            };
            writeln!(
                out,
                "  {:>5}  left as it is: {} ({}/{}{detail})",
                run.index, status.state, status.steps, status.total
            )?;
            continue;
        }
        let done = delaylab::learner::slim(&run.dir.join(CHECKPOINT_DIR), keep_weights)?;
        freed += done.freed;
        slimmed += 1;
        let kept = if done.kept.is_empty() {
            "meta.ron".to_string()
        } else {
            format!("meta.ron, {}", done.kept.join(", "))
        };
        let removed = if done.removed.is_empty() {
            "nothing to remove".to_string()
        } else {
            format!("removed {} ({})", done.removed.join(", "), megabytes(done.freed))
        };
        writeln!(out, "  {:>5}  kept {kept}; {removed}", run.index)?;
    }
    writeln!(
        out,
        "{slimmed} finished runs slimmed ({} freed), {left} not finished left as they are",
        megabytes(freed)
    )?;
    Ok(())
}

fn megabytes(bytes: u64) -> String {
    format!("{:.1} MB", bytes as f64 / 1e6)
}
