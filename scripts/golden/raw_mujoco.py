"""An independent re-implementation of the twelve tasks on plain `mujoco`
calls, loading the model files shipped in assets/ — the procedure and the
formulas as tests/golden/README.md states them, i.e. what the Rust side does.
check.py replays the golden cases through it to prove that the notes are
complete and exact (no gymnasium / dm_control code runs here).
"""

import os

import numpy as np
import mujoco

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

GYM_XML = {
    "HalfCheetah-v4": "half_cheetah.xml",
    "HumanoidStandup-v4": "humanoidstandup.xml",
    "Reacher-v4": "reacher.xml",
    "Swimmer-v4": "swimmer.xml",
    "Hopper-v4": "hopper.xml",
    "Walker2d-v4": "walker2d.xml",
}
GYM_FRAME_SKIP = {
    "HalfCheetah-v4": 5,
    "HumanoidStandup-v4": 5,
    "Reacher-v4": 2,
    "Swimmer-v4": 4,
    "Hopper-v4": 4,
    "Walker2d-v4": 4,
}
GYM_LIMIT = {"Reacher-v4": 50}
DMC_CONTROL_TIMESTEP = {"finger": 0.02, "hopper": 0.02, "walker": 0.025}  # others: one physics step


# ---------------------------------------------------------------- dm_control rewards.tolerance

def _sigmoid(x, value_at_1, sigmoid):
    if sigmoid == "gaussian":
        scale = np.sqrt(-2 * np.log(value_at_1))
        return np.exp(-0.5 * (x * scale) ** 2)
    if sigmoid == "linear":
        scale = 1 - value_at_1
        scaled_x = x * scale
        return np.where(abs(scaled_x) < 1, 1 - scaled_x, 0.0)
    if sigmoid == "quadratic":
        scale = np.sqrt(1 - value_at_1)
        scaled_x = x * scale
        return np.where(abs(scaled_x) < 1, 1 - scaled_x**2, 0.0)
    raise ValueError(sigmoid)


def tolerance(x, bounds=(0.0, 0.0), margin=0.0, sigmoid="gaussian", value_at_margin=0.1):
    lower, upper = bounds
    in_bounds = np.logical_and(lower <= x, x <= upper)
    if margin == 0:
        value = np.where(in_bounds, 1.0, 0.0)
    else:
        d = np.where(x < lower, lower - x, x - upper) / margin
        value = np.where(in_bounds, 1.0, _sigmoid(d, value_at_margin, sigmoid))
    return float(value) if np.isscalar(x) else value


# ---------------------------------------------------------------- common


class RawEnv:
    def __init__(self, model):
        self.m = model
        self.d = mujoco.MjData(model)
        self.t = 0

    def set_state(self, qpos, qvel):
        mujoco.mj_resetData(self.m, self.d)
        self.d.qacc_warmstart[:] = 0.0
        self.d.qpos[:] = qpos
        self.d.qvel[:] = qvel
        mujoco.mj_forward(self.m, self.d)
        self.t = 0
        return self.obs()


class RawGym(RawEnv):
    def __init__(self, name):
        super().__init__(mujoco.MjModel.from_xml_path(os.path.join(REPO, "assets", "gym", GYM_XML[name])))
        self.name = name
        self.frame_skip = GYM_FRAME_SKIP[name]
        self.dt = self.m.opt.timestep * self.frame_skip
        self.limit = GYM_LIMIT.get(name, 1000)

    def obs(self):
        d, n = self.d, self.name
        if n in ("HalfCheetah-v4",):
            return np.concatenate([d.qpos[1:], d.qvel])
        if n in ("Hopper-v4", "Walker2d-v4"):
            return np.concatenate([d.qpos[1:], np.clip(d.qvel, -10, 10)])
        if n == "Swimmer-v4":
            return np.concatenate([d.qpos[2:], d.qvel])
        if n == "Reacher-v4":
            th = d.qpos[:2]
            return np.concatenate([np.cos(th), np.sin(th), d.qpos[2:], d.qvel[:2], self._fingertip_to_target()])
        if n == "HumanoidStandup-v4":
            return np.concatenate(
                [d.qpos[2:], d.qvel, d.cinert.ravel(), d.cvel.ravel(), d.qfrc_actuator, d.cfrc_ext.ravel()]
            )
        raise ValueError(n)

    def _fingertip_to_target(self):
        return self.d.body("fingertip").xpos - self.d.body("target").xpos

    def step(self, a):
        d, n = self.d, self.name
        a = np.asarray(a, dtype=np.float64)
        x_before = d.qpos[0]
        if n == "Reacher-v4":
            reward = -np.linalg.norm(self._fingertip_to_target()) + -np.square(a).sum()
        d.ctrl[:] = a
        mujoco.mj_step(self.m, d, nstep=self.frame_skip)
        mujoco.mj_rnePostConstraint(self.m, d)
        terminated = False
        if n in ("HalfCheetah-v4", "Swimmer-v4", "Hopper-v4", "Walker2d-v4"):
            v = (d.qpos[0] - x_before) / self.dt
            w = {"HalfCheetah-v4": 0.1, "Swimmer-v4": 1e-4}.get(n, 1e-3)
            ctrl_cost = w * np.sum(np.square(a))
            if n in ("HalfCheetah-v4", "Swimmer-v4"):
                reward = 1.0 * v - ctrl_cost
            else:
                reward = (1.0 * v + 1.0) - ctrl_cost
                z, angle = d.qpos[1:3]
                if n == "Hopper-v4":
                    state = np.concatenate([d.qpos, d.qvel])[2:]
                    healthy = bool(np.all((-100.0 < state) & (state < 100.0))) and 0.7 < z < float("inf") and -0.2 < angle < 0.2
                else:
                    healthy = 0.8 < z < 2.0 and -1.0 < angle < 1.0
                terminated = not healthy
        elif n == "HumanoidStandup-v4":
            uph_cost = (d.qpos[2] - 0) / self.m.opt.timestep
            quad_ctrl_cost = 0.1 * np.square(d.ctrl).sum()
            quad_impact_cost = min(0.5e-6 * np.square(d.cfrc_ext).sum(), 10)
            reward = uph_cost - quad_ctrl_cost - quad_impact_cost + 1
        self.t += 1
        return self.obs(), float(reward), terminated, self.t >= self.limit


class RawDmc(RawEnv):
    def __init__(self, domain, task):
        super().__init__(mujoco.MjModel.from_xml_path(os.path.join(REPO, "assets", "dmc", domain + ".xml")))
        self.domain, self.task = domain, task
        if domain == "finger":  # Spin.initialize_episode edits the model
            self.m.site("target").rgba[3] = 0
            self.m.site("tip").rgba[3] = 0
            self.m.dof_damping[self.m.joint("hinge").dofadr[0]] = 0.03
        ct = DMC_CONTROL_TIMESTEP.get(domain)
        self.n_sub = 1 if ct is None else int(round(ct / self.m.opt.timestep))
        self.limit = 1000

    def xmat(self, body, entries):
        # entries of the row-major 3x3 matrix: xx=0 xy=1 xz=2 yx=3 yy=4 yz=5 zx=6 zy=7 zz=8
        idx = {"xx": 0, "xy": 1, "xz": 2, "zz": 8}
        return np.array([self.d.xmat[body, idx[e]] for e in entries])

    def sensor(self, name):
        return self.d.sensor(name).data

    def obs(self):
        d, m, dom = self.d, self.m, self.domain
        if dom == "acrobot":
            ua, la = m.body("upper_arm").id, m.body("lower_arm").id
            return np.concatenate([[d.xmat[ua, 2], d.xmat[la, 2]], [d.xmat[ua, 8], d.xmat[la, 8]], d.qvel])
        if dom == "cartpole":
            return np.concatenate([[d.qpos[0]], d.xmat[2:, [8, 2]].ravel(), d.qvel])
        if dom == "cheetah":
            return np.concatenate([d.qpos[1:], d.qvel])
        if dom == "finger":
            tip = self.sensor("tip")[[0, 2]] - self.sensor("spinner")[[0, 2]]
            pos = np.hstack([self.sensor("proximal"), self.sensor("distal"), tip])
            vel = np.concatenate([self.sensor("proximal_velocity"), self.sensor("distal_velocity"), self.sensor("hinge_velocity")])
            touch = np.log1p(np.concatenate([self.sensor("touchtop"), self.sensor("touchbottom")]))
            return np.concatenate([pos, vel, touch])
        if dom == "hopper":
            touch = np.log1p(np.concatenate([self.sensor("touch_toe"), self.sensor("touch_heel")]))
            return np.concatenate([d.qpos[1:], d.qvel, touch])
        if dom == "walker":
            return np.concatenate([d.xmat[1:, [0, 2]].ravel(), [d.xpos[m.body("torso").id, 2]], d.qvel])
        raise ValueError(dom)

    def reward(self):
        d, m, dom = self.d, self.m, self.domain
        if dom == "acrobot":
            dist = np.linalg.norm(d.site("target").xpos - d.site("tip").xpos)
            return tolerance(dist, bounds=(0, m.site("target").size[0]), margin=1)
        if dom == "cartpole":
            upright = (d.xmat[2:, 8] + 1) / 2
            centered = (1 + tolerance(d.qpos[0], margin=2)) / 2
            small_control = tolerance(d.ctrl.copy(), margin=1, value_at_margin=0, sigmoid="quadratic")[0]
            small_control = (4 + small_control) / 5
            small_velocity = (1 + tolerance(d.qvel[1:], margin=5).min()) / 2
            return upright.mean() * small_control * small_velocity * centered
        if dom == "cheetah":
            return tolerance(self.sensor("torso_subtreelinvel")[0], bounds=(10, float("inf")), margin=10, value_at_margin=0, sigmoid="linear")
        if dom == "finger":
            return float(self.sensor("hinge_velocity")[0] <= -15.0)
        if dom == "hopper":
            height = d.xipos[m.body("torso").id, 2] - d.xipos[m.body("foot").id, 2]
            standing = tolerance(height, (0.6, 2))
            hopping = tolerance(self.sensor("torso_subtreelinvel")[0], bounds=(2, float("inf")), margin=1, value_at_margin=0.5, sigmoid="linear")
            return standing * hopping
        if dom == "walker":
            torso = m.body("torso").id
            standing = tolerance(d.xpos[torso, 2], bounds=(1.2, float("inf")), margin=0.6)
            upright = (1 + d.xmat[torso, 8]) / 2
            stand_reward = (3 * standing + upright) / 4
            move = tolerance(self.sensor("torso_subtreelinvel")[0], bounds=(1, float("inf")), margin=0.5, value_at_margin=0.5, sigmoid="linear")
            return stand_reward * (5 * move + 1) / 6
        raise ValueError(dom)

    def step(self, a):
        m, d = self.m, self.d
        d.ctrl[:] = a
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
            mujoco.mj_step(m, d, nstep=self.n_sub)
        else:
            mujoco.mj_step2(m, d)
            if self.n_sub > 1:
                mujoco.mj_step(m, d, nstep=self.n_sub - 1)
        mujoco.mj_step1(m, d)
        r = self.reward()
        self.t += 1
        return self.obs(), float(r), False, self.t >= self.limit


def make(task):
    suite_name, rest = task.split("/", 1)
    if suite_name == "gym":
        return RawGym(rest)
    return RawDmc(*rest.split("-", 1))
