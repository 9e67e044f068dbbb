//! The text the REPL prints for a checkpoint, a snapshot and an imagination.

use std::fmt::Write as _;

use crate::agent::probe::LatentTrace;
use crate::checkpoint::CheckpointMeta;

use super::*;

fn vector(values: &[f64]) -> String {
    values.iter().map(|v| format!("{v:+.3}")).collect::<Vec<_>>().join(" ")
}

/// The checkpoint's meta in a few lines.
pub fn describe_meta(meta: &CheckpointMeta) -> String {
    let eval = meta.evaluations.last().map_or_else(
        || "none".to_string(),
        |e| format!("{:.1} +- {:.1} at step {}", e.mean_return, e.std_return, e.env_steps),
    );
    format!(
        "checkpoint: {}{} ({} preset), strategy {}, trained at delay {}, evaluated at delay {}\n\
         {} env steps, {} updates; last evaluation {eval}",
        meta.task,
        meta.frame
            .map_or_else(String::new, |f| format!(" from {} x {} pixels", f.height, f.width)),
        meta.preset,
        meta.strategy.name(),
        crate::scenario::delay_label(&meta.train_delay),
        crate::scenario::delay_label(&meta.eval_delay),
        meta.env_steps,
        meta.updates
    )
}

/// An imagination against the truth, one line per step ahead.
pub fn describe_trace(trace: &LatentTrace) -> String {
    let mut out = format!(
        "imagined from o_{} at t {} ({} executed actions, then the actor's)\n   k  obs error  latent error",
        trace.anchor, trace.present, trace.executed
    );
    let show = |e: Option<f32>| e.map_or_else(|| "-".to_string(), |e| format!("{e:.4}"));
    for k in 0..trace.imagined.len() {
        let _ = write!(
            out,
            "\n{:>4}  {:>9}  {:>12}",
            k + 1,
            show(trace.obs_error[k]),
            show(trace.latent_error[k])
        );
    }
    out
}

/// The live step in a few lines: what the agent sees beside the truth.
pub fn describe_snapshot(s: &Snapshot) -> String {
    let (seen, truth) = match s.frame {
        None => (vector(&s.seen), vector(&s.truth)),
        Some(shape) => (
            describe_picture(&s.seen_frame, shape),
            describe_picture(&s.true_frame, shape),
        ),
    };
    format!(
        "t {} (sees o_{}), return {:.2}, last reward {:.3}{}\n  agent sees {seen}\n  truth      {truth}\n  pending    [{}]",
        s.t,
        s.obs_time,
        s.episode_return,
        s.last_reward,
        if s.over { ", episode over" } else { "" },
        vector(&s.pending)
    )
}

/// A picture in words: its size and mean colour (the TUI draws it).
fn describe_picture(pixels: &[u8], shape: crate::env::FrameShape) -> String {
    let mut sums = [0u64; 3];
    for rgb in pixels.chunks(3) {
        for (sum, &v) in sums.iter_mut().zip(rgb) {
            *sum += u64::from(v);
        }
    }
    let n = (pixels.len() / 3).max(1) as f64;
    format!(
        "a {} x {} picture, mean colour ({:.0}, {:.0}, {:.0})",
        shape.height,
        shape.width,
        sums[0] as f64 / n,
        sums[1] as f64 / n,
        sums[2] as f64 / n
    )
}
