use rand::SeedableRng;

use super::*;
use crate::env::PhysicsState;
use crate::env::{Env, TaskEnv};

fn make(kind: DmcTaskKind) -> TaskEnv<DmcTask> {
    TaskEnv::new(DmcTask::new(kind).expect("the model loads"))
}

fn rng(seed: u64) -> TaskRng {
    TaskRng::seed_from_u64(seed)
}

/// (obs dim, action dim, n_sub_steps, dt) per task.
fn expected(kind: DmcTaskKind) -> (usize, usize, usize, f64) {
    match kind {
        DmcTaskKind::AcrobotSwingup => (6, 1, 1, 0.01),
        DmcTaskKind::CartpoleBalance => (5, 1, 1, 0.01),
        DmcTaskKind::CheetahRun => (17, 6, 1, 0.01),
        DmcTaskKind::FingerSpin => (9, 2, 2, 0.02),
        DmcTaskKind::HopperHop => (15, 4, 4, 0.02),
        DmcTaskKind::WalkerWalk => (24, 6, 10, 0.025),
    }
}

#[test]
fn specs_match_dm_control() {
    for kind in DmcTaskKind::ALL {
        let task = DmcTask::new(kind).unwrap();
        let (obs_dim, action_dim, n_sub_steps, dt) = expected(kind);
        let spec = task.spec();
        assert_eq!(spec.name, kind.name());
        assert_eq!(spec.obs_dim(), obs_dim, "{}", kind.name());
        assert_eq!(spec.action_dim(), action_dim, "{}", kind.name());
        assert_eq!(task.n_sub_steps(), n_sub_steps, "{}", kind.name());
        assert!(
            (spec.dt - dt).abs() < 1e-12,
            "{}: dt {}",
            kind.name(),
            spec.dt
        );
        assert_eq!(spec.episode_limit, 1000, "{}", kind.name());
        match &spec.action {
            ActionSpace::Continuous { low, high } => {
                assert!(low.iter().all(|&l| l == -1.0) && high.iter().all(|&h| h == 1.0));
            }
            ActionSpace::Discrete { .. } => panic!("continuous actions expected"),
        }
        let velocities = spec.velocity_indices();
        let nv = task.sim().unwrap().nv();
        assert_eq!(
            velocities.len(),
            if kind == DmcTaskKind::FingerSpin {
                3
            } else {
                nv
            }
        );
        assert!(spec.obs_fields.iter().all(|f| f.size > 0));
    }
}

#[test]
fn integrators_pick_the_legacy_stepping_path() {
    for kind in DmcTaskKind::ALL {
        let task = DmcTask::new(kind).unwrap();
        let rk4 = matches!(
            kind,
            DmcTaskKind::AcrobotSwingup | DmcTaskKind::CartpoleBalance
        );
        assert_eq!(task.rk4, rk4, "{}", kind.name());
    }
}

#[test]
fn n_steps_must_divide_the_control_timestep() {
    assert_eq!(compute_n_steps("t", 0.025, 0.0025).unwrap(), 10);
    assert_eq!(compute_n_steps("t", 0.02, 0.005).unwrap(), 4);
    assert!(compute_n_steps("t", 0.025, 0.01).is_err());
    assert!(compute_n_steps("t", 0.001, 0.01).is_err());
}

#[test]
fn rollouts_stay_finite_with_rewards_in_unit_interval() {
    for kind in DmcTaskKind::ALL {
        let mut env = make(kind);
        let mut r = rng(7);
        env.reset(Some(1));
        let spec = env.spec().clone();
        for t in 0..300 {
            let mut action = spec.action.sample(&mut r);
            if t % 3 == 0 {
                // Beyond the bounds: passed on unclipped, as in dm_control.
                action.iter_mut().for_each(|a| *a *= 3.0);
            }
            let step = env.step(&action).unwrap();
            assert!(
                (0.0..=1.0).contains(&step.reward),
                "{} reward {}",
                kind.name(),
                step.reward
            );
            assert!(!step.terminated);
            assert!(
                env.observation().iter().all(|v| v.is_finite()),
                "{}",
                kind.name()
            );
        }
    }
}

#[test]
fn episodes_truncate_after_1000_steps() {
    let mut env = make(DmcTaskKind::CartpoleBalance);
    env.reset(Some(0));
    for t in 1..=1000 {
        let step = env.step(&[0.0]).unwrap();
        assert_eq!(step.truncated, t == 1000);
        assert!(!step.terminated);
    }
}

#[test]
fn resets_are_reproducible_and_differ_across_seeds() {
    for kind in DmcTaskKind::ALL {
        let mut env = make(kind);
        env.reset(Some(11));
        let (state_a, obs_a) = (env.physics_state().unwrap(), env.observation().to_vec());
        env.step(&vec![0.5; env.spec().action_dim()]).unwrap();
        env.reset(Some(11));
        assert_eq!(env.physics_state().unwrap(), state_a, "{}", kind.name());
        assert_eq!(env.observation(), obs_a.as_slice(), "{}", kind.name());
        env.reset(Some(12));
        assert_ne!(
            env.physics_state().unwrap().qpos,
            state_a.qpos,
            "{}",
            kind.name()
        );
        // No seed: the stream continues, so successive episodes differ.
        let before = env.physics_state().unwrap();
        env.reset(None);
        assert_ne!(
            env.physics_state().unwrap().qpos,
            before.qpos,
            "{}",
            kind.name()
        );
    }
}

#[test]
fn reset_observation_is_the_observation_of_the_reset_state() {
    // set_physics_state with the reset state reproduces the reset
    // observation (both end in a forward pass at that state).
    for kind in DmcTaskKind::ALL {
        let mut env = make(kind);
        env.reset(Some(5));
        let obs = env.observation().to_vec();
        let state = env.physics_state().unwrap();
        env.set_physics_state(&state).unwrap();
        for (a, b) in obs.iter().zip(env.observation()) {
            assert!(
                (a - b).abs() <= 1e-12 * a.abs().max(1.0),
                "{}: {a} vs {b}",
                kind.name()
            );
        }
    }
}

#[test]
fn steps_leave_kinematics_in_sync_with_the_state() {
    // Legacy stepping ends with mj_step1: a fresh forward pass changes no
    // position- or velocity-derived observation.
    for kind in [
        DmcTaskKind::WalkerWalk,
        DmcTaskKind::AcrobotSwingup,
        DmcTaskKind::CheetahRun,
    ] {
        let mut env = make(kind);
        env.reset(Some(2));
        let action = vec![0.3; env.spec().action_dim()];
        for _ in 0..5 {
            env.step(&action).unwrap();
        }
        let obs = env.observation().to_vec();
        let mut task = DmcTask::new(kind).unwrap();
        let state = env.physics_state().unwrap();
        task.sim_mut()
            .unwrap()
            .set_state(kind.name(), &state)
            .unwrap();
        let mut again = vec![0.0; obs.len()];
        task.observe(&mut again);
        assert_eq!(obs, again, "{}", kind.name());
    }
}

#[test]
fn finger_resets_are_collision_free_with_the_task_model_edits() {
    let mut task = DmcTask::new(DmcTaskKind::FingerSpin).unwrap();
    let mut r = rng(3);
    let (target, tip, hinge) = match task.layout {
        Layout::Finger {
            target_site,
            tip_site,
            hinge_dof,
            ..
        } => (target_site, tip_site, hinge_dof),
        _ => unreachable!(),
    };
    for _ in 0..50 {
        task.reset(&mut r);
        let sim = task.sim().unwrap();
        assert_eq!(sim.ncon(), 0);
        let model = sim.model();
        assert_eq!(model.dof_damping()[hinge], 0.03);
        assert_eq!(model.site_rgba()[target][3], 0.0);
        assert_eq!(model.site_rgba()[tip][3], 0.0);
        assert!(sim.data().qvel().iter().all(|&v| v == 0.0));
    }
}

#[test]
fn initial_state_distributions() {
    use std::f64::consts::PI;
    let mut r = rng(9);
    let n = 300;
    let mut acrobot = DmcTask::new(DmcTaskKind::AcrobotSwingup).unwrap();
    let mut cartpole = DmcTask::new(DmcTaskKind::CartpoleBalance).unwrap();
    let mut walker = DmcTask::new(DmcTaskKind::WalkerWalk).unwrap();
    let mut cheetah = DmcTask::new(DmcTaskKind::CheetahRun).unwrap();
    let mut cart_qvel_sq = 0.0;
    let mut walker_rooty = Vec::new();
    for _ in 0..n {
        acrobot.reset(&mut r);
        let qpos = acrobot.sim.data().qpos();
        assert!(qpos.iter().all(|q| (-PI..PI).contains(q)));
        assert!(acrobot.sim.data().qvel().iter().all(|&v| v == 0.0));

        cartpole.reset(&mut r);
        let data = cartpole.sim.data();
        assert!((-0.1..0.1).contains(&data.qpos()[0]));
        assert!((-0.034..0.034).contains(&data.qpos()[1]));
        cart_qvel_sq += data.qvel().iter().map(|v| v * v).sum::<f64>();

        walker.reset(&mut r);
        let data = walker.sim.data();
        // rootz and rootx are unlimited slides: left at 0; rooty is an
        // unlimited hinge: uniform in [-pi, pi).
        assert_eq!(&data.qpos()[..2], &[0.0, 0.0]);
        walker_rooty.push(data.qpos()[2]);
        let model = walker.sim.model();
        for j in 3..model.ffi().njnt as usize {
            let [low, high] = model.jnt_range()[j];
            let q = data.qpos()[model.jnt_qposadr()[j] as usize];
            assert!(low <= q && q <= high);
        }
        assert!(data.qvel().iter().all(|&v| v == 0.0));
    }
    // qvel ~ 0.01 N(0, 1): E[v^2] = 1e-4 per component.
    let mean_sq = cart_qvel_sq / (2 * n) as f64;
    assert!((0.7e-4..1.3e-4).contains(&mean_sq), "{mean_sq}");
    assert!(walker_rooty.iter().any(|&q| q < -2.0) && walker_rooty.iter().any(|&q| q > 2.0));

    // Cheetah settles for 200 physics steps, then the clock restarts.
    for _ in 0..5 {
        cheetah.reset(&mut r);
        assert_eq!(cheetah.sim.time(), 0.0);
        assert!(cheetah.sim.data().qvel().iter().any(|&v| v != 0.0));
    }
}

#[test]
fn cartpole_reward_reads_the_raw_control() {
    // small_control = (4 + tolerance(u, margin 1, value 0, quadratic)) / 5,
    // from the unclipped control: |u| >= 1 gives 4/5, u = 0 gives 1.
    let mut task = DmcTask::new(DmcTaskKind::CartpoleBalance).unwrap();
    let mut r = rng(0);
    task.reset(&mut r);
    let state = task.sim.state();
    let mut reward_at = |u: f64| {
        task.sim.set_state("t", &state).unwrap();
        task.step(&[u], &mut r).0
    };
    let (r0, r_half, r_two) = (reward_at(0.0), reward_at(0.5), reward_at(2.0));
    assert!(r0 > r_half && r_half > r_two);
    // Dynamics change little in one step; the control factor dominates.
    assert!((r_two / r0 - 0.8).abs() < 0.01, "{}", r_two / r0);
    assert!((r_half / r0 - 0.95).abs() < 0.01, "{}", r_half / r0);
}

/// The number arrays after each `"key":[` in `text`, parsed exactly
/// (serde_json without `float_roundtrip` can be off by an ulp).
fn exact_arrays(text: &str, key: &str) -> Vec<Vec<f64>> {
    let pat = format!("\"{key}\":[");
    text.match_indices(&pat)
        .map(|(at, _)| {
            let rest = &text[at + pat.len()..];
            let end = rest.find(']').unwrap();
            rest[..end]
                .split(',')
                .filter(|s| !s.is_empty())
                .map(|s| s.parse::<f64>().unwrap())
                .collect()
        })
        .collect()
}

/// Temporary: compares against tests/golden/dmc-*.json.gz until
/// tests/golden.rs exists. Run with `-- --ignored --nocapture`.
#[test]
#[ignore]
fn golden_scratch() {
    use base64::Engine;
    use std::io::Read;
    let b64 = |s: &serde_json::Value| {
        base64::engine::general_purpose::STANDARD
            .decode(s.as_str().unwrap())
            .unwrap()
    };
    for kind in DmcTaskKind::ALL {
        let path = format!(
            "{}/tests/golden/{}.json.gz",
            env!("CARGO_MANIFEST_DIR"),
            kind.name().replace('/', "-")
        );
        let Ok(file) = std::fs::File::open(&path) else {
            println!("{path}: missing");
            continue;
        };
        let mut text = String::new();
        flate2::read::GzDecoder::new(file)
            .read_to_string(&mut text)
            .unwrap();
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        let (qposes, qvels, rewardss) = (
            exact_arrays(&text, "qpos"),
            exact_arrays(&text, "qvel"),
            exact_arrays(&text, "reward"),
        );
        let mut env = make(kind);
        let nu = env.spec().action_dim();
        let d = env.spec().obs_dim();
        assert_eq!(doc["obs_dim"].as_u64().unwrap() as usize, d);
        assert_eq!(
            doc["episode_limit"].as_u64().unwrap() as usize,
            env.spec().episode_limit
        );
        for (i, case) in doc["cases"].as_array().unwrap().iter().enumerate() {
            let steps = case["steps"].as_u64().unwrap() as usize;
            let actions: Vec<f64> = b64(&case["actions"])
                .chunks(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect();
            let obs: Vec<f64> = b64(&case["obs"])
                .chunks(4)
                .map(|c| f64::from(f32::from_le_bytes(c.try_into().unwrap())))
                .collect();
            let rewards = &rewardss[i];
            env.reset(Some(case["reset_seed"].as_u64().unwrap()));
            let state = PhysicsState {
                qpos: qposes[i].clone(),
                qvel: qvels[i].clone(),
            };
            env.set_physics_state(&state).unwrap();
            let (mut max_obs, mut max_rew, mut first_bad) = (0.0f64, 0.0f64, None);
            let mut check_obs =
                |t: usize, got: &[f64], max_obs: &mut f64, first_bad: &mut Option<usize>| {
                    for (a, b) in got.iter().zip(&obs[t * d..(t + 1) * d]) {
                        let a32 = f64::from(*a as f32);
                        let err = (a32 - b).abs() / b.abs().max(1.0);
                        *max_obs = max_obs.max(err);
                        if err > 1e-6 && first_bad.is_none() {
                            *first_bad = Some(t);
                        }
                    }
                };
            check_obs(0, env.observation(), &mut max_obs, &mut first_bad);
            let mut trunc_ok = true;
            for t in 0..steps {
                let step = env.step(&actions[t * nu..(t + 1) * nu]).unwrap();
                check_obs(t + 1, env.observation(), &mut max_obs, &mut first_bad);
                max_rew = max_rew.max((step.reward - rewards[t]).abs());
                trunc_ok &= step.truncated == case["truncated"][t].as_bool().unwrap();
                trunc_ok &= step.terminated == case["terminated"][t].as_bool().unwrap();
            }
            println!(
                "{} {}: max obs rel err {:.3e}, max reward err {:.3e}, first obs step > 1e-6: {:?}, flags ok {}",
                kind.name(),
                case["name"].as_str().unwrap(),
                max_obs,
                max_rew,
                first_bad,
                trunc_ok
            );
        }
    }
}

/// Temporary: dumps qpos, qvel, qacc_warmstart per step of one golden case
/// to /tmp/dmccheck/rs.bin (DMC_DUMP="task case").
#[test]
#[ignore]
fn golden_dump() {
    use base64::Engine;
    use std::io::Read;
    let spec = std::env::var("DMC_DUMP").unwrap();
    let (task, cname) = spec.split_once(' ').unwrap();
    let kind = DmcTaskKind::ALL
        .into_iter()
        .find(|k| k.name() == task)
        .unwrap();
    let path = format!(
        "{}/tests/golden/{}.json.gz",
        env!("CARGO_MANIFEST_DIR"),
        task.replace('/', "-")
    );
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap())
        .read_to_string(&mut text)
        .unwrap();
    let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
    let i = doc["cases"]
        .as_array()
        .unwrap()
        .iter()
        .position(|c| c["name"] == cname)
        .unwrap();
    let case = &doc["cases"][i];
    let actions: Vec<f64> = base64::engine::general_purpose::STANDARD
        .decode(case["actions"].as_str().unwrap())
        .unwrap()
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mut env = make(kind);
    let nu = env.spec().action_dim();
    env.reset(Some(case["reset_seed"].as_u64().unwrap()));
    env.set_physics_state(&PhysicsState {
        qpos: exact_arrays(&text, "qpos")[i].clone(),
        qvel: exact_arrays(&text, "qvel")[i].clone(),
    })
    .unwrap();
    let mut out = Vec::new();
    let mut row = |env: &TaskEnv<DmcTask>| {
        let data = env.sim().unwrap().data();
        for v in data
            .qpos()
            .iter()
            .chain(data.qvel())
            .chain(data.qacc_warmstart())
        {
            out.extend_from_slice(&v.to_le_bytes());
        }
    };
    row(&env);
    for a in actions.chunks(nu) {
        env.step(a).unwrap();
        row(&env);
    }
    std::fs::write("/tmp/dmccheck/rs.bin", out).unwrap();
}
