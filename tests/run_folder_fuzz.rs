//! Every file a run folder holds, fuzzed: random bytes, and the shipped
//! checkpoint's files with bytes flipped, cut short or grown. A run folder
//! is untrusted input (another machine, a copy, an old version), so reading
//! one may refuse, but never panic, hang, or allocate what a field claims.
//! Bounded for CI: a few dozen cases per file.

mod common;

use std::path::Path;

use delaylab::model::device::DeviceKind;
use proptest::prelude::*;

/// The shipped pendulum checkpoint's files, read once.
fn shipped() -> &'static [(String, Vec<u8>)] {
    static FILES: std::sync::OnceLock<Vec<(String, Vec<u8>)>> = std::sync::OnceLock::new();
    FILES.get_or_init(|| {
        let dir = common::repo("checkpoints/pendulum/checkpoint");
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        files.sort();
        files
    })
}

/// A damage to apply to a file's bytes.
#[derive(Clone, Debug)]
enum Damage {
    Flip { at: usize, bit: u8 },
    Cut { keep: usize },
    Grow { bytes: Vec<u8> },
    Replace { bytes: Vec<u8> },
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Damage::Flip { at, bit }),
        any::<usize>().prop_map(|keep| Damage::Cut { keep }),
        proptest::collection::vec(any::<u8>(), 1..64).prop_map(|bytes| Damage::Grow { bytes }),
        proptest::collection::vec(any::<u8>(), 0..512).prop_map(|bytes| Damage::Replace { bytes }),
    ]
}

fn apply(bytes: &[u8], damage: &Damage) -> Vec<u8> {
    let mut out = bytes.to_vec();
    match damage {
        Damage::Flip { at, bit } if !out.is_empty() => {
            let i = at % out.len();
            out[i] ^= 1 << bit;
        }
        Damage::Flip { .. } => {}
        Damage::Cut { keep } => out.truncate(keep % (out.len() + 1)),
        Damage::Grow { bytes } => out.extend_from_slice(bytes),
        Damage::Replace { bytes } => out.clone_from(bytes),
    }
    out
}

/// A copy of the shipped checkpoint in `dir` with `file` damaged.
fn damaged_checkpoint(dir: &Path, file: usize, damage: &Damage) -> std::path::PathBuf {
    let checkpoint = dir.join("checkpoint");
    std::fs::create_dir_all(&checkpoint).unwrap();
    let files = shipped();
    for (i, (name, bytes)) in files.iter().enumerate() {
        let bytes = if i == file % files.len() {
            apply(bytes, damage)
        } else {
            bytes.clone()
        };
        std::fs::write(checkpoint.join(name), bytes).unwrap();
    }
    checkpoint
}

/// A finished tiny run with its replay and optimisers (trained once).
fn trained_run() -> &'static Path {
    static RUN: std::sync::OnceLock<(tempfile::TempDir, std::path::PathBuf)> = std::sync::OnceLock::new();
    let (_, dir) = RUN.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let scenario = common::ScenarioText::train("fuzz")
            .set("strategy", "Latent")
            .set("delay", "Constant(1)")
            .set("model", "(preset: \"tiny\")")
            .set(
                "train",
                "(env_steps: 200, prefill: 100, envs: 1, batch: 2, seq_len: 8, train_ratio: 16, checkpoint_every: 0)",
            )
            .out_dir(&tmp.path().join("runs"))
            .write(tmp.path(), "fuzz.ron");
        common::stdout_of(&["train", scenario.to_str().unwrap(), "--quiet"]);
        let run = common::only_run_dir(&tmp.path().join("runs/fuzz"), "0000-");
        (tmp, run)
    });
    dir
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// meta.ron or model.bpk damaged: reading and loading refuse or work.
    #[test]
    fn a_damaged_checkpoint_loads_or_is_refused(file in 0usize..8, damage in damage()) {
        let tmp = tempfile::tempdir().unwrap();
        let checkpoint = damaged_checkpoint(tmp.path(), file, &damage);
        if let Ok(meta) = delaylab::checkpoint::read_meta(&checkpoint) {
            let device = DeviceKind::Flex.device().unwrap();
            let _ = delaylab::learner::load(&checkpoint, &meta, &device);
        }
    }

    /// A run's histories, damaged or random: resuming them cuts them back
    /// or refuses, and never loses the rows before the checkpoint.
    #[test]
    fn damaged_histories_resume_or_are_refused(
        csv in proptest::collection::vec(any::<u8>(), 0..400),
        jsonl in proptest::collection::vec(any::<u8>(), 0..400),
        events in proptest::collection::vec(any::<u8>(), 0..400),
        steps in 0u64..1000,
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let good = "env_steps,eval_return\n100,-5\n";
        let mut csv_text = good.as_bytes().to_vec();
        csv_text.extend_from_slice(&csv);
        std::fs::write(tmp.path().join("metrics.csv"), &csv_text).unwrap();
        std::fs::write(tmp.path().join("metrics.jsonl"), &jsonl).unwrap();
        std::fs::write(tmp.path().join("events.out.tfevents.1.host.1.0"), &events).unwrap();
        if delaylab::train::metrics::MetricsLog::resume(tmp.path(), steps.max(100)).is_ok() {
            let kept = std::fs::read_to_string(tmp.path().join("metrics.csv")).unwrap_or_default();
            prop_assert!(kept.starts_with(good), "{kept:?}");
        }
    }

    /// Any file of a trained run's checkpoint (the replay and the
    /// optimisers too) damaged: resuming refuses or trains on.
    #[test]
    fn a_damaged_run_resumes_or_is_refused(file in 0usize..16, damage in damage()) {
        let source = trained_run().join("checkpoint");
        let tmp = tempfile::tempdir().unwrap();
        let run = tmp.path().join("run");
        let checkpoint = run.join("checkpoint");
        std::fs::create_dir_all(&checkpoint).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&source)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        for (i, name) in names.iter().enumerate() {
            let bytes = std::fs::read(source.join(name)).unwrap();
            let bytes = if i == file % names.len() { apply(&bytes, &damage) } else { bytes };
            std::fs::write(checkpoint.join(name), bytes).unwrap();
        }
        let _ = delaylab::train::Trainer::resume(&run, delaylab::train::TrainOptions::default());
    }

    /// eval.json, random or damaged.
    #[test]
    fn a_damaged_results_file_reads_or_is_refused(bytes in proptest::collection::vec(any::<u8>(), 0..600), damage in damage()) {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("eval.json");
        let valid = br#"[{"checkpoint":"c","task":"t","strategy":"Latent","trained_strategy":"Latent","trained_delay":"2","delay":"3","observability":"full","mode":"Mean","seed":0,"env_steps":1,"returns":[1.0],"mean_return":1.0,"std_return":0.0,"outside_training":false}]"#;
        for text in [bytes.clone(), apply(valid, &damage)] {
            std::fs::write(&path, &text).unwrap();
            let _ = delaylab::eval::read_results(&path);
            let _ = delaylab::report::evals::find_evaluations(&[tmp.path().to_path_buf()]);
        }
    }
}
