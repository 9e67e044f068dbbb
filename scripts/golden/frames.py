"""Golden camera frames rendered by the Python reference (dm_control).

For dm_control suite cartpole-balance and cheetah-run this loads the suite
environment, sets a fixed state (qpos below, qvel = 0) inside
physics.reset_context() and renders camera 0 at 64x64, at two qualities:
"fast", with shadows and multisampling off (vis.quality.shadowsize = 0,
vis.quality.offsamples = 0, before the first render, as delaylab's default
renders), and "full", dm_control's default settings untouched (files ending
in -full.ppm). Each frame is written as binary PPM (P6, header
"P6\\n64 64\\n255\\n", RGB, top row first) to tests/golden/frames/, and the
states, camera and library versions go to tests/golden/frames/states.json.
Each frame is rendered twice (the state set again in between) and must be
byte-identical.

Run from the repository root, in the venv that scripts/golden/generate.sh
creates (.deps/golden-venv), with an offscreen OpenGL backend:

    MUJOCO_GL=egl PYOPENGL_PLATFORM=egl .deps/golden-venv/bin/python scripts/golden/frames.py
"""

import json
import os
import sys
from importlib.metadata import version
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "tests" / "golden" / "frames"
SIZE = 64
CAMERA_ID = 0

TASKS = [
    ("cartpole", "balance", [0.3, 0.5]),
    ("cheetah", "run", [0.0, 0.0, 0.1, 0.3, -0.3, 0.2, -0.2, 0.4, -0.1]),
]


def render(physics, qpos):
    with physics.reset_context():
        physics.data.qpos[:] = qpos
        physics.data.qvel[:] = 0
    img = physics.render(height=SIZE, width=SIZE, camera_id=CAMERA_ID)
    assert img.shape == (SIZE, SIZE, 3) and img.dtype == np.uint8, (img.shape, img.dtype)
    return np.ascontiguousarray(img)


def gl_renderer(physics):
    from OpenGL import GL

    def query():
        return " / ".join(GL.glGetString(e).decode()
                          for e in (GL.GL_VENDOR, GL.GL_RENDERER, GL.GL_VERSION))

    with physics.contexts.gl.make_current() as ctx:
        return ctx.call(query)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    record = {
        "generator": {
            "mujoco": mujoco.__version__,
            "dm_control": version("dm_control"),
            "numpy": np.__version__,
            "python": sys.version.split()[0],
            "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
        },
        "render": {"height": SIZE, "width": SIZE, "camera_id": CAMERA_ID,
                   "qualities": {"fast": {"shadowsize": 0, "offsamples": 0},
                                 "full": "the model's own vis.quality (dm_control's default)"},
                   "format": "PPM P6, RGB uint8, top row first"},
        "frames": [],
    }
    ok = True
    for (domain, task, q), quality in [(t, quality) for t in TASKS for quality in ("fast", "full")]:
        # A fresh environment per quality: the settings are read when the
        # first render makes the context.
        env = suite.load(domain, task)
        physics = env.physics
        model = physics.model
        if quality == "fast":
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
        nq, nv = int(model.nq), int(model.nv)
        qpos = (list(q) + [0.0] * nq)[:nq]
        if len(q) != nq:
            print(f"{domain}-{task}: nq={nq} differs from {len(q)} given values; using {qpos}")
        img = render(physics, qpos)
        if "gl_renderer" not in record["generator"]:
            record["generator"]["gl_renderer"] = gl_renderer(physics)
        again = render(physics, qpos)
        deterministic = img.tobytes() == again.tobytes()
        ok &= deterministic

        name = f"dmc-{domain}-{task}-{SIZE}.ppm" if quality == "fast" else f"dmc-{domain}-{task}-{SIZE}-full.ppm"
        data = f"P6\n{SIZE} {SIZE}\n255\n".encode() + img.tobytes()
        (OUT / name).write_bytes(data)

        colours = len(np.unique(img.reshape(-1, 3), axis=0))
        mean = [round(float(m), 3) for m in img.reshape(-1, 3).mean(axis=0)]
        cam = mujoco.mj_id2name(model.ptr, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_ID)
        print(f"{name}: nq={nq} nv={nv} qpos={qpos} camera={CAMERA_ID} ({cam}) "
              f"pixels={len(img.tobytes())} distinct_colours={colours} mean_rgb={mean} "
              f"deterministic={deterministic}")
        record["frames"].append({
            "file": name, "task": f"dmc/{domain}-{task}", "quality": quality,
            "shadowsize": int(model.vis.quality.shadowsize),
            "offsamples": int(model.vis.quality.offsamples),
            "domain": domain, "task_name": task,
            "nq": nq, "nv": nv, "qpos": qpos, "qvel": [0.0] * nv,
            "camera_id": CAMERA_ID, "camera_name": cam,
            "height": SIZE, "width": SIZE,
            "distinct_colours": colours, "mean_rgb": mean,
        })
    (OUT / "states.json").write_text(json.dumps(record, indent=2) + "\n")
    if not ok:
        sys.exit("a second render of the same state differed")


if __name__ == "__main__":
    main()
