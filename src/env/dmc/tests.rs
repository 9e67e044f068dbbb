use rand::SeedableRng;

use super::*;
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
        assert!((spec.dt - dt).abs() < 1e-12, "{}: dt {}", kind.name(), spec.dt);
        assert_eq!(spec.episode_limit, 1000, "{}", kind.name());
        match &spec.action {
            ActionSpace::Continuous { low, high } => {
                assert!(low.iter().all(|&l| l == -1.0) && high.iter().all(|&h| h == 1.0));
            }
            ActionSpace::Discrete { .. } => panic!("continuous actions expected"),
        }
        let velocities = spec.velocity_indices();
        let nv = task.sim().unwrap().nv();
        assert_eq!(velocities.len(), if kind == DmcTaskKind::FingerSpin { 3 } else { nv });
        assert!(spec.obs_fields.iter().all(|f| f.size > 0));
    }
}

#[test]
fn integrators_pick_the_legacy_stepping_path() {
    for kind in DmcTaskKind::ALL {
        let task = DmcTask::new(kind).unwrap();
        let rk4 = matches!(kind, DmcTaskKind::AcrobotSwingup | DmcTaskKind::CartpoleBalance);
        assert_eq!(task.rk4(), rk4, "{}", kind.name());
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
            assert!(env.observation().iter().all(|v| v.is_finite()), "{}", kind.name());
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
        assert_ne!(env.physics_state().unwrap().qpos, state_a.qpos, "{}", kind.name());
        // No seed: the stream continues, so successive episodes differ.
        let before = env.physics_state().unwrap();
        env.reset(None);
        assert_ne!(env.physics_state().unwrap().qpos, before.qpos, "{}", kind.name());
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
            assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0), "{}: {a} vs {b}", kind.name());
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
        task.sim_mut().unwrap().set_state(kind.name(), &state).unwrap();
        let mut again = vec![0.0; obs.len()];
        task.observe(&mut again);
        assert_eq!(obs, again, "{}", kind.name());
    }
}

#[test]
fn finger_resets_are_collision_free_with_the_task_model_edits() {
    let mut task = DmcTask::new(DmcTaskKind::FingerSpin).unwrap();
    let mut r = rng(3);
    let (target, tip, hinge) = {
        let (sim, name) = (task.sim().unwrap(), "dmc/finger-spin");
        (
            sim.site_id(name, "target").unwrap(),
            sim.site_id(name, "tip").unwrap(),
            sim.joint_dof_adr(name, "hinge").unwrap(),
        )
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
        let qpos = acrobot.physics.sim.data().qpos();
        assert!(qpos.iter().all(|q| (-PI..PI).contains(q)));
        assert!(acrobot.physics.sim.data().qvel().iter().all(|&v| v == 0.0));

        cartpole.reset(&mut r);
        let data = cartpole.physics.sim.data();
        assert!((-0.1..0.1).contains(&data.qpos()[0]));
        assert!((-0.034..0.034).contains(&data.qpos()[1]));
        cart_qvel_sq += data.qvel().iter().map(|v| v * v).sum::<f64>();

        walker.reset(&mut r);
        let data = walker.physics.sim.data();
        // rootz and rootx are unlimited slides: left at 0; rooty is an
        // unlimited hinge: uniform in [-pi, pi).
        assert_eq!(&data.qpos()[..2], &[0.0, 0.0]);
        walker_rooty.push(data.qpos()[2]);
        let model = walker.physics.sim.model();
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
        assert_eq!(cheetah.physics.sim.time(), 0.0);
        assert!(cheetah.physics.sim.data().qvel().iter().any(|&v| v != 0.0));
    }
}

#[test]
fn cartpole_reward_reads_the_raw_control() {
    // small_control = (4 + tolerance(u, margin 1, value 0, quadratic)) / 5,
    // from the unclipped control: |u| >= 1 gives 4/5, u = 0 gives 1.
    let mut task = DmcTask::new(DmcTaskKind::CartpoleBalance).unwrap();
    let mut r = rng(0);
    task.reset(&mut r);
    let state = task.physics.sim.state();
    let mut reward_at = |u: f64| {
        task.physics.sim.set_state("t", &state).unwrap();
        task.step(&[u], &mut r).0
    };
    let (r0, r_half, r_two) = (reward_at(0.0), reward_at(0.5), reward_at(2.0));
    assert!(r0 > r_half && r_half > r_two);
    // Dynamics change little in one step; the control factor dominates.
    assert!((r_two / r0 - 0.8).abs() < 0.01, "{}", r_two / r0);
    assert!((r_half / r0 - 0.95).abs() < 0.01, "{}", r_half / r0);
}
