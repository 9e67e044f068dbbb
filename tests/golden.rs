//! Parity with the Python reference implementations (Gymnasium v4 and
//! dm_control over mujoco 3.17.0): trajectories and initial-state
//! distributions recorded by `scripts/golden/generate.sh` into
//! `tests/golden/` (see its README for the exact procedure).
//!
//! Tolerances. Both sides call the same MuJoCo 3.17.0 library with the same
//! states and actions (both f64, stored exactly), so the physics is the same
//! computation and agrees bit for bit; what may differ is only our own
//! arithmetic on top of it (sums in another order, libm's cos/sin against
//! numpy's: a few ulp) and the golden observations' storage as f32
//! (relative rounding error below 6e-8). Hence observations within 1e-6
//! relative (with a 1e-9 absolute floor for values near zero) and rewards,
//! stored as f64, within 1e-9 relative. A wrong formula, a missing substep
//! or a lagging quantity is off by far more than these.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use base64::Engine;
use delaylab::env::{self, Env, PhysicsState};
use serde::Deserialize;

const OBS_RTOL: f64 = 1e-6;
const OBS_ATOL: f64 = 1e-9;
const REWARD_RTOL: f64 = 1e-9;
const REWARD_ATOL: f64 = 1e-12;

#[derive(Deserialize)]
struct GoldenFile {
    task: String,
    obs_dim: usize,
    action_dim: usize,
    episode_limit: usize,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
    control_dt: f64,
    cases: Vec<Case>,
    reset_stats: ResetStats,
}

#[derive(Deserialize)]
struct Case {
    name: String,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    steps: usize,
    /// base64 of f64 little-endian, steps x action_dim.
    actions: String,
    /// base64 of f32 little-endian, (steps + 1) x obs_dim.
    obs: String,
    reward: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

#[derive(Deserialize)]
struct ResetStats {
    n: usize,
    qpos_mean: Vec<f64>,
    qpos_std: Vec<f64>,
    qvel_mean: Vec<f64>,
    qvel_std: Vec<f64>,
    obs_mean: Vec<f64>,
    obs_std: Vec<f64>,
    qpos_kurtosis: Vec<f64>,
    qvel_kurtosis: Vec<f64>,
    obs_kurtosis: Vec<f64>,
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn load(file: &str) -> GoldenFile {
    let path = golden_dir().join(file);
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .read_to_string(&mut text)
        .unwrap();
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn decode<const N: usize, T>(b64: &str, from: fn([u8; N]) -> T) -> Vec<T> {
    let bytes = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
    assert_eq!(bytes.len() % N, 0);
    bytes.chunks_exact(N).map(|c| from(c.try_into().unwrap())).collect()
}

fn close(got: f64, want: f64, rtol: f64, atol: f64) -> bool {
    (got - want).abs() <= atol + rtol * want.abs()
}

/// Replays every case of a golden file; returns the failures.
fn replay(file: &str) -> Vec<String> {
    let golden = load(file);
    let mut env = env::make(&golden.task).unwrap();
    let spec = env.spec().clone();
    let mut failures = Vec::new();
    let mut check = |ok: bool, what: String| {
        if !ok && failures.len() < 20 {
            failures.push(what);
        }
    };
    check(
        spec.obs_dim() == golden.obs_dim,
        format!("obs dim {} != {}", spec.obs_dim(), golden.obs_dim),
    );
    check(spec.action_dim() == golden.action_dim, "action dim".into());
    check(spec.episode_limit == golden.episode_limit, "episode limit".into());
    check(
        (spec.dt - golden.control_dt).abs() < 1e-12,
        format!("dt {} != {}", spec.dt, golden.control_dt),
    );
    if let env::ActionSpace::Continuous { low, high } = &spec.action {
        // The reference's Box stores its bounds as float32.
        let bounds_match =
            |ours: &[f64], theirs: &[f64]| ours.iter().zip(theirs).all(|(a, b)| close(*a, *b, 1e-7, 0.0));
        check(
            bounds_match(low, &golden.action_low) && bounds_match(high, &golden.action_high),
            "action bounds".into(),
        );
    }
    for case in &golden.cases {
        let actions = decode(&case.actions, f64::from_le_bytes);
        let obs: Vec<f64> = decode(&case.obs, f32::from_le_bytes)
            .into_iter()
            .map(f64::from)
            .collect();
        assert_eq!(actions.len(), case.steps * golden.action_dim);
        assert_eq!(obs.len(), (case.steps + 1) * golden.obs_dim);
        env.reset(Some(0));
        env.set_physics_state(&PhysicsState {
            qpos: case.qpos.clone(),
            qvel: case.qvel.clone(),
        })
        .unwrap();
        let obs_mismatch = |t: usize, got: &[f64]| {
            let want = &obs[t * golden.obs_dim..(t + 1) * golden.obs_dim];
            (0..got.len())
                .find(|&i| !close(got[i], want[i], OBS_RTOL, OBS_ATOL))
                .map(|i| {
                    format!(
                        "{} case {} t={t}: obs[{i}] = {} but the reference has {}",
                        golden.task, case.name, got[i], want[i]
                    )
                })
        };
        if let Some(failure) = obs_mismatch(0, env.observation()) {
            check(false, failure);
            continue;
        }
        for t in 0..case.steps {
            let step = env
                .step(&actions[t * golden.action_dim..(t + 1) * golden.action_dim])
                .unwrap();
            let what = |field: &str, got: String, want: String| {
                format!(
                    "{} case {} step {}: {field} = {got} but the reference has {want}",
                    golden.task,
                    case.name,
                    t + 1
                )
            };
            let mut case_failures = Vec::new();
            case_failures.extend(obs_mismatch(t + 1, env.observation()));
            if !close(step.reward, case.reward[t], REWARD_RTOL, REWARD_ATOL) {
                case_failures.push(what("reward", step.reward.to_string(), case.reward[t].to_string()));
            }
            if step.terminated != case.terminated[t] || step.truncated != case.truncated[t] {
                case_failures.push(what(
                    "(terminated, truncated)",
                    format!("{:?}", (step.terminated, step.truncated)),
                    format!("{:?}", (case.terminated[t], case.truncated[t])),
                ));
            }
            if !case_failures.is_empty() {
                // Later steps of a diverged case say nothing new.
                for failure in case_failures {
                    check(false, failure);
                }
                break;
            }
        }
    }
    failures
}

/// Resets drawn on our side for the distribution comparison.
const RESETS: usize = 5000;

/// Compares the task's initial-state distribution with the reference's
/// (RESETS of ours against the reference's 20000), per component: means
/// within 5 standard errors and standard deviations within 5 standard
/// errors of a standard deviation.
/// The latter depends on the tails (it is sd * sqrt((kurtosis - 1) / 4n)),
/// so it uses the larger kurtosis of the two samples: touch sensors at
/// reset, zero but for rare poses that start in contact, vary far more from
/// sample to sample than uniform angles do. Loose enough not to fail by
/// chance over the ~1200 comparisons (5 sigma), tight enough to catch a 10%
/// error in a spread, a wrong range or centre, or a component that never
/// moves.
fn reset_distribution(file: &str) -> Vec<String> {
    let golden = load(file);
    let stats = &golden.reset_stats;
    let (n, n_ref) = (RESETS as f64, stats.n as f64);
    let mut env = env::make(&golden.task).unwrap();
    let mut samples: BTreeMap<&str, Vec<Vec<f64>>> = BTreeMap::new();
    env.reset(Some(12345));
    for _ in 0..RESETS {
        env.reset(None);
        let state = env.physics_state().unwrap();
        samples.entry("qpos").or_default().push(state.qpos);
        samples.entry("qvel").or_default().push(state.qvel);
        samples.entry("obs").or_default().push(env.observation().to_vec());
    }
    let mut failures = Vec::new();
    for (name, mean_ref, std_ref, kurtosis_ref) in [
        ("qpos", &stats.qpos_mean, &stats.qpos_std, &stats.qpos_kurtosis),
        ("qvel", &stats.qvel_mean, &stats.qvel_std, &stats.qvel_kurtosis),
        ("obs", &stats.obs_mean, &stats.obs_std, &stats.obs_kurtosis),
    ] {
        let rows = &samples[name];
        for i in 0..mean_ref.len() {
            let values: Vec<f64> = rows.iter().map(|r| r[i]).collect();
            let mean = values.iter().sum::<f64>() / n;
            let moment = |k: i32| values.iter().map(|v| (v - mean).powi(k)).sum::<f64>() / n;
            let std = moment(2).sqrt();
            let se_mean = (std * std / n + std_ref[i] * std_ref[i] / n_ref).sqrt();
            let mean_ok = (mean - mean_ref[i]).abs() <= 5.0 * se_mean + 1e-9;
            let kurtosis_ours = if std > 0.0 { moment(4) / std.powi(4) } else { 1.0 };
            let kurtosis = kurtosis_ours.max(kurtosis_ref[i]);
            let se_std = ((kurtosis - 1.0) / 4.0 * (std * std / n + std_ref[i] * std_ref[i] / n_ref)).sqrt();
            let std_ok = (std - std_ref[i]).abs() <= 5.0 * se_std + 1e-9;
            if !(mean_ok && std_ok) {
                failures.push(format!(
                    "{} {name}[{i}]: mean {mean:.6} sd {std:.6}, the reference has mean {:.6} sd {:.6}",
                    golden.task, mean_ref[i], std_ref[i]
                ));
            }
        }
    }
    failures
}

macro_rules! golden_tests {
    ($($test:ident, $reset_test:ident: $file:literal;)*) => {
        $(
            #[test]
            fn $test() {
                let failures = replay($file);
                assert!(failures.is_empty(), "{}", failures.join("\n"));
            }

            #[test]
            fn $reset_test() {
                let failures = reset_distribution($file);
                assert!(failures.is_empty(), "{}", failures.join("\n"));
            }
        )*

        /// Every golden file is exercised by a test above.
        #[test]
        fn every_golden_file_is_tested() {
            let tested = [$($file),*];
            let mut files: Vec<String> = std::fs::read_dir(golden_dir())
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .filter(|f| f.ends_with(".json.gz"))
                .collect();
            files.sort();
            for f in &files {
                assert!(tested.contains(&f.as_str()), "{f} has no test");
            }
            assert_eq!(files.len(), 12);
        }
    };
}

golden_tests! {
    gym_half_cheetah, gym_half_cheetah_reset: "gym-HalfCheetah-v4.json.gz";
    gym_humanoid_standup, gym_humanoid_standup_reset: "gym-HumanoidStandup-v4.json.gz";
    gym_reacher, gym_reacher_reset: "gym-Reacher-v4.json.gz";
    gym_swimmer, gym_swimmer_reset: "gym-Swimmer-v4.json.gz";
    gym_hopper, gym_hopper_reset: "gym-Hopper-v4.json.gz";
    gym_walker2d, gym_walker2d_reset: "gym-Walker2d-v4.json.gz";
    dmc_acrobot_swingup, dmc_acrobot_swingup_reset: "dmc-acrobot-swingup.json.gz";
    dmc_cartpole_balance, dmc_cartpole_balance_reset: "dmc-cartpole-balance.json.gz";
    dmc_cheetah_run, dmc_cheetah_run_reset: "dmc-cheetah-run.json.gz";
    dmc_finger_spin, dmc_finger_spin_reset: "dmc-finger-spin.json.gz";
    dmc_hopper_hop, dmc_hopper_hop_reset: "dmc-hopper-hop.json.gz";
    dmc_walker_walk, dmc_walker_walk_reset: "dmc-walker-walk.json.gz";
}

/// A golden camera frame: its task, the state drawn, and the PPM file
/// that dm_control 1.0.50 rendered of it (`scripts/golden/frames.py`).
const FRAMES: [(&str, &[f64], &str); 2] = [
    ("dmc/cartpole-balance", &[0.3, 0.5], "dmc-cartpole-balance-64.ppm"),
    (
        "dmc/cheetah-run",
        &[0.0, 0.0, 0.1, 0.3, -0.3, 0.2, -0.2, 0.4, -0.1],
        "dmc-cheetah-run-64.ppm",
    ),
];

fn read_ppm(path: &Path) -> (usize, usize, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header = b"P6\n64 64\n255\n";
    assert!(bytes.starts_with(header), "{}: not a 64 x 64 P6 file", path.display());
    (64, 64, bytes[header.len()..].to_vec())
}

/// Our frames against dm_control's, drawn by the same MuJoCo library with
/// the same settings (camera 0; shadows and multisampling off for the fast
/// quality, dm_control's defaults for the full one). On the
/// same Mesa they agree byte for byte (so they do on the machine that made
/// them: Mesa 22.3.6, llvmpipe); another GL driver rasterises geom edges
/// and shades slightly differently, which moves a few percent of the
/// pixels along edges and leaves the mean nearly unchanged. Hence: a mean
/// absolute difference of at most 1 level (of 255) and at most 3 % of the
/// pixels off by more than 24 levels in some channel. A wrong camera or a
/// missing texture changes most of the picture; shadows left on change
/// pixels by up to 90 levels on these frames.
/// Our frame of `task` in the state with positions `qpos` (at rest).
fn frame_of(task: &str, qpos: &[f64], shape: delaylab::env::FrameShape) -> Vec<u8> {
    use delaylab::env::PixelObs;
    let mut inner = env::make(task).unwrap();
    inner.reset(Some(0));
    let mut env = PixelObs::new(inner, 0, shape).unwrap();
    env.reset(Some(0));
    let state = PhysicsState {
        qpos: qpos.to_vec(),
        qvel: vec![0.0; qpos.len()],
    };
    env.set_physics_state(&state).unwrap();
    env.frame().to_vec()
}

/// The mean absolute difference of two frames, in levels of 255.
fn mean_difference(a: &[u8], b: &[u8]) -> f64 {
    a.iter().zip(b).map(|(&x, &y)| f64::from(x.abs_diff(y))).sum::<f64>() / a.len() as f64
}

/// The two qualities are two pictures: full quality's shadows and smoothed
/// edges move the mean by more than a level on these frames.
#[test]
fn full_quality_frames_differ_from_fast_ones() {
    use delaylab::env::{FrameShape, RenderQuality};
    if let Err(why) = delaylab::env::pixels::availability() {
        eprintln!("skipped: no offscreen rendering here ({why})");
        return;
    }
    for (task, qpos, _) in FRAMES {
        let [fast, full] = RenderQuality::ALL.map(|q| frame_of(task, qpos, FrameShape::square(64).with_quality(q)));
        let mean = mean_difference(&fast, &full);
        eprintln!("{task}: fast and full differ by {mean:.3} levels on average");
        assert!(
            mean > 0.5,
            "{task}: fast and full frames differ by only {mean:.3} levels"
        );
    }
}

#[test]
fn camera_frames_match_dm_control() {
    use delaylab::env::{FrameShape, RenderQuality};
    if let Err(why) = delaylab::env::pixels::availability() {
        eprintln!("skipped: no offscreen rendering here ({why})");
        return;
    }
    for ((task, qpos, file), quality) in FRAMES.iter().flat_map(|f| RenderQuality::ALL.map(|q| (f, q))) {
        // dm_control's default rendering (shadows, multisampling) in the
        // `-full` files.
        let file = match quality {
            RenderQuality::Fast => file.to_string(),
            RenderQuality::Full => file.replace(".ppm", "-full.ppm"),
        };
        let (height, width, golden) = read_ppm(&golden_dir().join("frames").join(&file));
        let ours = frame_of(task, qpos, FrameShape { height, width, quality });
        let task = format!("{task} ({})", quality.name());
        assert_eq!(ours.len(), golden.len(), "{task}");
        let mean = mean_difference(&ours, &golden);
        let far = ours
            .chunks(3)
            .zip(golden.chunks(3))
            .filter(|(a, b)| a.iter().zip(b.iter()).any(|(&x, &y)| x.abs_diff(y) > 24))
            .count();
        let pixels = height * width;
        eprintln!("{task}: mean difference {mean:.3} levels, {far} of {pixels} pixels off by more than 24");
        assert!(mean <= 1.0, "{task}: mean difference {mean:.3} levels");
        assert!(
            far * 100 <= 3 * pixels,
            "{task}: {far} of {pixels} pixels differ by more than 24 levels"
        );
    }
}
