#!/usr/bin/env python3
"""Self-check of tests/golden/*.json.gz (run by generate.sh after generate.py).

1. The model files in assets/ compile to the same models the references load.
2. Each file has the documented layout.
3. Every case is replayed from its qpos/qvel through a fresh reference
   environment that was reset with a different seed: observations (float32),
   rewards (float64) and flags must be bit-identical. This proves the
   procedure leaves nothing to the environment's history.
4. dm_control: stepping through the real control.Environment.step (up to the
   episode end) gives the same trajectory as the generator's own stepping.
5. raw_mujoco.py, which uses only plain mujoco calls on assets/ and the formulas
   of tests/golden/README.md, reproduces every case.
"""

import argparse
import glob
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402
import mujoco  # noqa: E402

import golden_lib as gl  # noqa: E402
import raw_mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402

KINDS = {"random", "structured", "bounds", "beyond-bounds", "long"}


class Checker:
    def __init__(self):
        self.failures = []
        self.passed = 0

    def ok(self, cond, what):
        if cond:
            self.passed += 1
        else:
            self.failures.append(what)
            print("FAIL: " + what, flush=True)
        return cond


def mjb(model):
    buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


def check_assets(c):
    for task in gl.ALL_TASKS:
        raw = raw_mujoco.make(task)
        ref = gl.make_runner(task, 0)  # fresh: the dm_control model is not yet edited by a reset
        m = mujoco.MjModel.from_xml_path(
            os.path.join(raw_mujoco.REPO, "assets", *(
                ("gym", raw_mujoco.GYM_XML[task[4:]]) if task.startswith("gym/") else ("dmc", ref.domain + ".xml")
            ))
        )
        # Gymnasium sets the offscreen buffer size (rendering only) after loading.
        m.vis.global_.offwidth = ref.model.vis.global_.offwidth
        m.vis.global_.offheight = ref.model.vis.global_.offheight
        c.ok(mjb(m) == mjb(ref.model), "%s: assets model differs from the reference's model" % task)
        del raw


def compare(c, label, want, obs, rew, term, trunc):
    o32 = np.asarray(obs, dtype="<f4")
    exact_obs = o32.shape == want["obs"].shape and o32.tobytes() == want["obs"].tobytes()
    rew = np.asarray(rew, dtype=np.float64)
    exact_rew = rew.shape == want["reward"].shape and rew.tobytes() == want["reward"].tobytes()
    flags = list(term) == want["terminated"] and list(trunc) == want["truncated"]
    if not exact_obs and o32.shape == want["obs"].shape:
        diff = np.abs(o32.astype(np.float64) - want["obs"].astype(np.float64))
        i = np.unravel_index(np.argmax(diff), diff.shape)
        label_o = " (max obs diff %.3g at row %d col %d)" % (diff[i], i[0], i[1])
    else:
        label_o = ""
    if not exact_rew and rew.shape == want["reward"].shape:
        label_r = " (max reward diff %.3g)" % np.max(np.abs(rew - want["reward"]))
    else:
        label_r = ""
    c.ok(exact_obs, label + ": observations differ" + label_o)
    c.ok(exact_rew, label + ": rewards differ" + label_r)
    c.ok(flags, label + ": terminated/truncated differ")


def decode(doc, case):
    T, nu, d = case["steps"], doc["action_dim"], doc["obs_dim"]
    return {
        "actions": gl.unb64(case["actions"], "<f8", (T, nu)),
        "obs": gl.unb64(case["obs"], "<f4", (T + 1, d)),
        "reward": np.array(case["reward"], dtype=np.float64),
        "terminated": case["terminated"],
        "truncated": case["truncated"],
    }


def check_file(c, path, versions):
    doc = gl.read_json_gz(path)
    task = doc["task"]
    c.ok(os.path.basename(path) == gl.file_stem(task) + ".json.gz", "%s: file name does not match task" % path)
    c.ok(doc["generator"] == versions, "%s: generated with %r, installed %r" % (task, doc["generator"], versions))
    runner0 = gl.make_runner(task, 0)
    c.ok(doc["nq"] == runner0.model.nq and doc["nv"] == runner0.model.nv and doc["action_dim"] == runner0.model.nu,
         "%s: dims" % task)
    c.ok(doc["episode_limit"] == runner0.episode_limit, "%s: episode_limit" % task)
    names = [case["name"] for case in doc["cases"]]
    c.ok(len(set(names)) == len(names), "%s: case names not unique" % task)
    kinds = [case["kind"] for case in doc["cases"]]
    c.ok(set(kinds) <= KINDS and kinds.count("random") >= 2 and {"structured", "bounds", "beyond-bounds"} <= set(kinds),
         "%s: case kinds %r" % (task, kinds))
    st = doc["reset_stats"]
    c.ok(len(st["qpos_mean"]) == doc["nq"] and len(st["qvel_std"]) == doc["nv"] and len(st["obs_mean"]) == doc["obs_dim"],
         "%s: reset_stats dims" % task)

    for case in doc["cases"]:
        label = "%s/%s" % (task, case["name"])
        want = decode(doc, case)
        T = case["steps"]
        c.ok(T >= 200 and len(case["reward"]) == T and len(case["terminated"]) == T and len(case["truncated"]) == T,
             label + ": lengths")
        c.ok(len(case["qpos"]) == doc["nq"] and len(case["qvel"]) == doc["nv"], label + ": state dims")
        lim = doc["episode_limit"]
        c.ok(case["truncated"] == [t + 1 >= lim for t in range(T)], label + ": truncated is not (step >= limit)")
        low, high = np.array(doc["action_low"]), np.array(doc["action_high"])
        a = want["actions"]
        inside = np.all((a >= low) & (a <= high))
        if case["kind"] == "beyond-bounds":
            c.ok(not inside and np.all(np.abs(a - (low + high) / 2) <= 3 * (high - low) / 2 + 1e-6), label + ": beyond-bounds range")
        else:
            c.ok(bool(inside), label + ": actions outside the bounds")
        if case["kind"] == "bounds":
            c.ok(bool(np.all((a == low) | (a == high))), label + ": bounds case not exactly at the bounds")
        qpos, qvel = np.array(case["qpos"]), np.array(case["qvel"])

        # 3. fresh reference environment, reset with another seed first.
        runner, _, _, _ = gl.start_case(task, case["reset_seed"] + 500)
        obs, rew, term, trunc = gl.rollout(runner, qpos, qvel, a)
        compare(c, label + " [fresh reference env]", want, obs, rew, term, trunc)

        # 4. dm_control's own Environment.step up to the end of the episode.
        if task.startswith("dmc/"):
            runner, _, _, _ = gl.start_case(task, case["reset_seed"] + 900)
            runner.set_state(qpos, qvel)
            env = runner.env
            n = min(T, runner.episode_limit)
            obs2, rew2 = [], []
            for k in range(n):
                ts = env.step(a[k])
                obs2.append(control.flatten_observation(ts.observation)[control.FLAT_OBSERVATION_KEY])
                rew2.append(ts.reward)
                c.ok(ts.last() == (k + 1 == runner.episode_limit), label + ": step type at %d" % (k + 1))
            o = np.asarray(obs2, dtype="<f4")
            c.ok(o.tobytes() == want["obs"][1 : n + 1].tobytes(), label + " [Environment.step]: observations differ")
            c.ok(np.asarray(rew2, dtype=np.float64).tobytes() == want["reward"][:n].tobytes(),
                 label + " [Environment.step]: rewards differ")

        # 5. plain mujoco on assets/, following the README.
        raw = raw_mujoco.make(task)
        obs = [raw.set_state(qpos, qvel)]
        rew, term, trunc = [], [], []
        for k in range(T):
            o, r, te, tr = raw.step(a[k])
            obs.append(o)
            rew.append(r)
            term.append(te)
            trunc.append(tr)
        compare(c, label + " [raw mujoco + README formulas]", want, np.array(obs), rew, term, trunc)
    return task, len(doc["cases"])


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--dir", default="tests/golden")
    args = ap.parse_args()
    versions = gl.check_versions()
    c = Checker()
    check_assets(c)
    paths = sorted(glob.glob(os.path.join(args.dir, "*.json.gz")))
    c.ok(len(paths) == len(gl.ALL_TASKS), "expected %d golden files, found %d" % (len(gl.ALL_TASKS), len(paths)))
    seen = set()
    for p in paths:
        task, n = check_file(c, p, versions)
        seen.add(task)
        print("checked %-28s %d cases" % (task, n), flush=True)
    c.ok(seen == set(gl.ALL_TASKS), "missing tasks %r" % sorted(set(gl.ALL_TASKS) - seen))
    print("%d passed, %d failed" % (c.passed, len(c.failures)))
    sys.exit(1 if c.failures else 0)


if __name__ == "__main__":
    main()
