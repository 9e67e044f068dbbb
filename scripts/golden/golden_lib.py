"""Shared code for the golden-trajectory generator and its self-check.

The procedure implemented here is the one documented in tests/golden/README.md;
the Rust tests reproduce it from the recorded initial state and actions.
"""

import os

# dm_control picks an OpenGL backend at import time; none is needed here.
os.environ.setdefault("MUJOCO_GL", "disable")

import base64  # noqa: E402
import gzip  # noqa: E402
import importlib.metadata  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import mujoco  # noqa: E402
import gymnasium as gym  # noqa: E402
from dm_control import suite  # noqa: E402
from dm_control.rl import control  # noqa: E402

# The v4 environments warn that they are deprecated; dm_control's cheetah.xml
# warns about the deprecated settotalmass attribute. Neither matters here.
warnings.filterwarnings("ignore")
try:
    from absl import logging as _absl_logging

    _absl_logging.set_verbosity(_absl_logging.ERROR)
except ImportError:  # pragma: no cover
    pass

# MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the working
# directory (cheetah.xml / half_cheetah.xml trigger the settotalmass
# deprecation warning on every load). Collect the messages instead.
MJ_WARNINGS = []
mujoco.set_mju_user_warning(MJ_WARNINGS.append)

GYM_TASKS = [
    "HalfCheetah-v4",
    "HumanoidStandup-v4",
    "Reacher-v4",
    "Swimmer-v4",
    "Hopper-v4",
    "Walker2d-v4",
]
DMC_TASKS = [
    ("acrobot", "swingup"),
    ("cartpole", "balance"),
    ("cheetah", "run"),
    ("finger", "spin"),
    ("hopper", "hop"),
    ("walker", "walk"),
]
ALL_TASKS = ["gym/" + n for n in GYM_TASKS] + ["dmc/%s-%s" % dt for dt in DMC_TASKS]

EXPECTED_VERSIONS = {"mujoco": "3.17.0", "gymnasium": "1.2.2", "dm_control": "1.0.50"}


def versions():
    v = {name: importlib.metadata.version(name) for name in EXPECTED_VERSIONS}
    v["numpy"] = np.__version__
    v["python"] = platform.python_version()
    return v


def check_versions():
    v = versions()
    bad = {k: v[k] for k, want in EXPECTED_VERSIONS.items() if v[k] != want}
    if bad:
        raise SystemExit("wrong package versions %r, want %r" % (bad, EXPECTED_VERSIONS))
    return v


def file_stem(task):
    """'gym/HalfCheetah-v4' -> 'gym-HalfCheetah-v4'."""
    return task.replace("/", "-")


# ----------------------------------------------------------------------------
# Encoding


def b64_f64(a):
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f8").tobytes()).decode("ascii")


def b64_f32(a):
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def unb64(s, dtype, shape):
    return np.frombuffer(base64.b64decode(s), dtype=dtype).reshape(shape)


def write_json_gz(path, obj):
    data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8")
    # mtime=0 and no file name in the header: the bytes depend only on the content.
    with open(path, "wb") as f:
        f.write(gzip.compress(data, compresslevel=9, mtime=0))


def read_json_gz(path):
    with open(path, "rb") as f:
        return json.loads(gzip.decompress(f.read()))


# ----------------------------------------------------------------------------
# Runners: one object per environment instance, same interface for both suites.


class GymRunner:
    """Drives a normal `gym.make(name)` environment (TimeLimit and all)."""

    suite_name = "gym"

    def __init__(self, name):
        self.name = name
        self.task = "gym/" + name
        self.env = gym.make(name)
        self.u = self.env.unwrapped
        self.model = self.u.model
        self.data = self.u.data
        self.episode_limit = int(self.env.spec.max_episode_steps)
        self.low = self.model.actuator_ctrlrange[:, 0].copy()
        self.high = self.model.actuator_ctrlrange[:, 1].copy()
        self.n_sub_steps = int(self.u.frame_skip)
        self.control_dt = float(self.u.dt)

    def reset(self, seed):
        obs, _ = self.env.reset(seed=int(seed))
        return self.data.qpos.copy(), self.data.qvel.copy(), np.asarray(obs, dtype=np.float64)

    def set_state(self, qpos, qvel):
        """Zero the warm start, write qpos/qvel, mj_forward (inside set_state)."""
        self.data.qacc_warmstart[:] = 0.0
        self.u.set_state(np.array(qpos, dtype=np.float64), np.array(qvel, dtype=np.float64))
        return np.asarray(self.u._get_obs(), dtype=np.float64)

    def step(self, action):
        obs, reward, terminated, truncated, _ = self.env.step(np.array(action, dtype=np.float64))
        return np.asarray(obs, dtype=np.float64), float(reward), bool(terminated), bool(truncated)


class DmcRunner:
    """Drives a dm_control suite task the way control.Environment.step does,
    without its automatic reset at the end of an episode."""

    suite_name = "dmc"

    def __init__(self, domain, task_name, seed):
        self.domain, self.task_name = domain, task_name
        self.task = "dmc/%s-%s" % (domain, task_name)
        self.env = suite.load(domain, task_name, task_kwargs={"random": int(seed)})
        self.physics = self.env.physics
        self.model = self.physics.model.ptr
        self.data = self.physics.data.ptr
        self.n_sub_steps = int(self.env._n_sub_steps)
        self.step_limit = self.env._step_limit  # float, as control.Environment has it
        self.episode_limit = int(round(self.step_limit))
        spec = self.env.action_spec()
        self.low = np.asarray(spec.minimum, dtype=np.float64).copy()
        self.high = np.asarray(spec.maximum, dtype=np.float64).copy()
        self.control_dt = float(self.env.control_timestep())
        self.step_count = 0

    def observation(self):
        obs = self.env.task.get_observation(self.physics)
        return np.asarray(control.flatten_observation(obs)[control.FLAT_OBSERVATION_KEY], dtype=np.float64)

    def reset(self, seed=None):
        """env.reset(); seed=None keeps the task's RandomState, otherwise it
        is replaced by RandomState(seed) first (same as a fresh suite.load)."""
        if seed is not None:
            self.env.task._random = np.random.RandomState(int(seed))
        ts = self.env.reset()
        self.step_count = 0
        obs = np.asarray(control.flatten_observation(ts.observation)[control.FLAT_OBSERVATION_KEY], dtype=np.float64)
        return self.data.qpos.copy(), self.data.qvel.copy(), obs

    def set_state(self, qpos, qvel):
        self.data.qacc_warmstart[:] = 0.0
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)
        self.step_count = 0
        return self.observation()

    def step(self, action):
        # control.Environment.step, minus the reset when the episode is over.
        task, physics = self.env.task, self.physics
        task.before_step(np.array(action, dtype=np.float64), physics)
        physics.step(self.n_sub_steps)
        task.after_step(physics)
        reward = task.get_reward(physics)
        obs = self.observation()
        self.step_count += 1
        truncated = self.step_count >= self.step_limit
        terminated = task.get_termination(physics) is not None
        return obs, float(reward), bool(terminated), bool(truncated)


def make_runner(task, seed=0):
    suite_name, rest = task.split("/", 1)
    if suite_name == "gym":
        return GymRunner(rest)
    domain, task_name = rest.split("-", 1)
    return DmcRunner(domain, task_name, seed)


def start_case(task, seed):
    """A fresh environment, reset normally with `seed`. Returns (runner, qpos, qvel, obs)."""
    runner = make_runner(task, seed)
    if runner.suite_name == "gym":
        qpos, qvel, obs = runner.reset(seed)
    else:
        qpos, qvel, obs = runner.reset()  # the RandomState(seed) given to suite.load
    return runner, qpos, qvel, obs


def rollout(runner, qpos, qvel, actions):
    """Set the state and step through `actions`; returns obs (T+1, d) float64,
    reward, terminated, truncated lists."""
    obs = [runner.set_state(qpos, qvel)]
    rewards, terms, truncs = [], [], []
    for a in actions:
        o, r, te, tr = runner.step(a)
        obs.append(o)
        rewards.append(r)
        terms.append(te)
        truncs.append(tr)
    return np.array(obs), rewards, terms, truncs
