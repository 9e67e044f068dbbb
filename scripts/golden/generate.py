#!/usr/bin/env python3
"""Writes tests/golden/<suite>-<name>.json.gz: reference trajectories of the
Gymnasium v4 and dm_control suite tasks (see tests/golden/README.md).

Run through scripts/golden/generate.sh, which sets up the pinned virtualenv.
Output is deterministic: the same package versions give byte-identical files.
"""

import argparse
import os
import sys
import time
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import golden_lib as gl  # noqa: E402

STEPS = 200
LONG_STEPS = 1010  # crosses the 1000-step episode limit
LONG_TASKS = {"gym/HalfCheetah-v4", "dmc/cheetah-run"}
CASE_SEED_BASE = 1000  # reset seed of case i: CASE_SEED_BASE + 100 i (+ k, below)
STATS_SEED_BASE = 100000  # reset_stats use seeds STATS_SEED_BASE .. + n - 1
STATS_N = 20000  # resets behind reset_stats: enough to see a 10% error in a spread
# Sparse-reward tasks: the reset seed of case i is the first of
# CASE_SEED_BASE + 100 i + k (k = 0, 1, ...) whose rollout earns at least this
# many positive rewards, so that the cases exercise the reward function
# (uniform random actions never spin finger-spin's spinner to 15 rad/s, so its
# random cases are exempt; its perturbed case starts the spinner at -20 rad/s).
MIN_POSITIVE_REWARDS = {
    "dmc/finger-spin": (5, {"structured", "bounds", "beyond-bounds"}),
    "dmc/hopper-hop": (5, {"random", "structured", "bounds", "beyond-bounds"}),
}
SEED_TRIES = 100


def perturb_qvel(task, runner, qvel, rng):
    """The perturbed case: qvel + 0.1 N(0, 1) (velocities only: positions may
    hold a quaternion, and dm_control resets may sit on contact constraints).
    finger-spin also gets the spinner turning at -20 rad/s, so that its
    reward (hinge velocity <= -15) and its hinge damping/frictionloss show."""
    qvel = qvel + 0.1 * rng.standard_normal(qvel.shape)
    if task == "dmc/finger-spin":
        qvel[runner.model.joint("hinge").dofadr[0]] = -20.0
    return qvel


def f32_within(a, low, high):
    """Round to float32 (so that f32 and f64 action pipelines see the same
    numbers), staying inside [low, high] where a was inside."""
    a = np.asarray(a, dtype=np.float64)
    r = a.astype(np.float32)
    low32 = np.broadcast_to(low, a.shape)
    high32 = np.broadcast_to(high, a.shape)
    inside = (a >= low32) & (a <= high32)
    over = inside & (r.astype(np.float64) > high32)
    under = inside & (r.astype(np.float64) < low32)
    r[over] = np.nextafter(r[over], np.float32(-np.inf))
    r[under] = np.nextafter(r[under], np.float32(np.inf))
    out = r.astype(np.float64)
    assert np.all((out >= low32) | ~inside) and np.all((out <= high32) | ~inside)
    return out


def make_actions(kind, rng, low, high, steps):
    nu = low.shape[0]
    mid, half = (low + high) / 2, (high - low) / 2
    t = np.arange(steps)[:, None]
    j = np.arange(nu)[None, :]
    if kind in ("random", "long"):
        return f32_within(rng.uniform(low, high, size=(steps, nu)), low, high)
    if kind == "structured":
        # A sinusoid per actuator, periods 7, 13, 19, ... steps, distinct phases,
        # 90% of the half-range; the second half of the case switches to a
        # square wave (bang-bang at 90%) of the same periods.
        period = 7.0 + 6.0 * j
        s = np.sin(2 * np.pi * t / period + 0.7 * j)
        s = np.where(t < steps // 2, s, np.sign(s))
        return f32_within(mid + 0.9 * half * s, low, high)
    if kind == "bounds":
        # Exactly low or high (the float64 ctrlrange values). The first half
        # alternates with a per-actuator period of 1..4 steps; the second half
        # picks low/high at random per entry.
        w = 1 + (j % 4)
        first = ((t // w) + j) % 2 == 0
        second = rng.integers(0, 2, size=(steps, nu)) == 1
        pick = np.where(t < steps // 2, first, second)
        return np.where(pick, high[None, :], low[None, :]).astype(np.float64)
    if kind == "beyond-bounds":
        # Up to 3x outside the range (about 2/3 of the entries are outside).
        a = mid + half * rng.uniform(-3.0, 3.0, size=(steps, nu))
        return a.astype(np.float32).astype(np.float64)
    raise ValueError(kind)


def case_plan(task):
    plan = [
        ("random-0", "random", STEPS, False),
        ("random-1-perturbed", "random", STEPS, True),
        ("structured-0", "structured", STEPS, False),
        ("bounds-0", "bounds", STEPS, False),
        ("beyond-bounds-0", "beyond-bounds", STEPS, False),
    ]
    if task in LONG_TASKS:
        plan.append(("long-0", "long", LONG_STEPS, False))
    return plan


def generate_task(task, out_dir, versions, stats_n):
    t0 = time.time()
    rng = np.random.default_rng(zlib.crc32(task.encode("utf-8")))
    cases = []
    notes = []
    meta = None
    for i, (name, kind, steps, perturb) in enumerate(case_plan(task)):
        min_pos, kinds = MIN_POSITIVE_REWARDS.get(task, (0, ()))
        if kind not in kinds or perturb:
            min_pos = 0
        # Draw the perturbation and the actions first: they do not depend on
        # the reset seed, so the seed search below changes nothing else.
        pert_seed = int(rng.integers(2**63))
        actions = None
        for k in range(SEED_TRIES if min_pos else 1):
            seed = CASE_SEED_BASE + 100 * i + k
            runner, qpos, qvel, reset_obs = gl.start_case(task, seed)
            if meta is None:
                meta = runner
            if actions is None:
                actions = make_actions(kind, rng, runner.low, runner.high, steps)
            if perturb:
                qvel = perturb_qvel(task, runner, qvel, np.random.default_rng(pert_seed))
            obs, rew, term, trunc = gl.rollout(runner, qpos, qvel, actions)
            if sum(r > 0 for r in rew) >= min_pos:
                break
        else:
            notes.append("%s: no reset seed in %d tries gave %d positive rewards" % (name, SEED_TRIES, min_pos))
        obs_dim = obs.shape[1]
        if not np.all(np.isfinite(obs)) or not np.all(np.isfinite(rew)):
            raise RuntimeError("%s %s: non-finite values" % (task, name))
        if not perturb:
            d = float(np.max(np.abs(obs[0] - reset_obs)))
            if d != 0.0:
                notes.append("%s: first observation differs from the reset observation by %.3g" % (name, d))
        cases.append(
            {
                "name": name,
                "kind": kind,
                "reset_seed": seed,
                "perturbed": perturb,
                "qpos": [float(x) for x in qpos],
                "qvel": [float(x) for x in qvel],
                "steps": steps,
                "actions": gl.b64_f64(actions),
                "obs": gl.b64_f32(obs),
                "reward": [float(x) for x in rew],
                "terminated": [bool(x) for x in term],
                "truncated": [bool(x) for x in trunc],
            }
        )
        if term and any(term):
            notes.append("%s: terminated first at step %d" % (name, term.index(True) + 1))

    stats = reset_stats(task, stats_n)
    model = meta.model
    doc = {
        "task": task,
        "generator": versions,
        "obs_dim": int(obs_dim),
        "action_dim": int(model.nu),
        "nq": int(model.nq),
        "nv": int(model.nv),
        "episode_limit": int(meta.episode_limit),
        "action_low": [float(x) for x in meta.low],
        "action_high": [float(x) for x in meta.high],
        "timestep": float(model.opt.timestep),
        "n_sub_steps": int(meta.n_sub_steps),
        "control_dt": float(meta.control_dt),
        "cases": cases,
        "reset_stats": stats,
    }
    path = os.path.join(out_dir, gl.file_stem(task) + ".json.gz")
    gl.write_json_gz(path, doc)
    return path, time.time() - t0, notes


def reset_stats(task, n):
    runner = gl.make_runner(task, STATS_SEED_BASE)
    qp, qv, ob = [], [], []
    for i in range(n):
        qpos, qvel, obs = runner.reset(STATS_SEED_BASE + i)
        qp.append(qpos)
        qv.append(qvel)
        ob.append(obs)
    qp, qv, ob = np.array(qp), np.array(qv), np.array(ob)

    def lst(a):
        return [float(x) for x in a]

    def kurtosis(a):
        # Fourth standardised moment per component (1 where it never varies):
        # the Rust test needs it to judge how much a standard deviation may
        # vary between samples.
        centred = a - a.mean(0)
        var = (centred**2).mean(0)
        m4 = (centred**4).mean(0)
        return np.where(var > 0, m4 / np.where(var > 0, var, 1.0) ** 2, 1.0)

    return {
        "n": n,
        "seed_start": STATS_SEED_BASE,
        "qpos_mean": lst(qp.mean(0)),
        "qpos_std": lst(qp.std(0)),
        "qvel_mean": lst(qv.mean(0)),
        "qvel_std": lst(qv.std(0)),
        "obs_mean": lst(ob.mean(0)),
        "obs_std": lst(ob.std(0)),
        "qpos_kurtosis": lst(kurtosis(qp)),
        "qvel_kurtosis": lst(kurtosis(qv)),
        "obs_kurtosis": lst(kurtosis(ob)),
        "qpos_min": lst(qp.min(0)),
        "qpos_max": lst(qp.max(0)),
        "qvel_min": lst(qv.min(0)),
        "qvel_max": lst(qv.max(0)),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="tests/golden", help="output folder (default tests/golden)")
    ap.add_argument("--tasks", nargs="*", default=gl.ALL_TASKS, help="subset of tasks")
    ap.add_argument("--stats-n", type=int, default=STATS_N, help="resets for reset_stats")
    args = ap.parse_args()
    versions = gl.check_versions()
    os.makedirs(args.out, exist_ok=True)
    t_all = time.time()
    for task in args.tasks:
        if task not in gl.ALL_TASKS:
            raise SystemExit("unknown task %s" % task)
        path, dt, notes = generate_task(task, args.out, versions, args.stats_n)
        print("%-45s %8d bytes %6.1f s" % (path, os.path.getsize(path), dt), flush=True)
        for n in notes:
            print("    note: " + n, flush=True)
    other = sorted(set(m for m in gl.MJ_WARNINGS if "settotalmass" not in m))
    for m in other:
        print("MuJoCo warning: " + m)
    print("total %.1f s" % (time.time() - t_all))


if __name__ == "__main__":
    main()
