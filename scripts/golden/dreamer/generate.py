"""Golden values of DreamerV3's learning core, computed by the reference
implementation itself (indylab/DelayedDreamer, the paper's JAX fork of
DreamerV3), for tests/dreamer_golden/.

    python generate.py REFERENCE_CHECKOUT OUT_DIR

The reference's modules are loaded from the checkout's `dreamerv3/` folder
as a package of their own, without running its `__init__.py` (which pulls
in the environments): `jaxutils.py`, `ninjax.py`, `nets.py`, `agent.py` and
`behaviors.py`
(with the `embodied` package it imports). Nothing of the
reference is copied; this script only calls it and writes what it returns.

Two files:
- functions.json, each function on inputs of its own:
  - symlog and symexp;
  - the two-hot distribution of the reward and critic heads (`DiscDist`,
    255 bins over [-20, 20] in symlog space): log-likelihood of targets
    inside, on and beyond the bins, and the mean;
  - the return normaliser (`Moments`, `perc_ema` with the paper's
    settings): offset and inverse scale after each of several batches;
  - the RSSM's categorical statistics with unimix (`RSSM._stats`: a linear
    layer, whose initial weights are exported, then the 1% uniform mix) and
    the dynamics and representation KL losses with free bits, on rows from
    near-uniform (clamped at the free bits) to sharp;
  - lambda returns (`VFunction.score`, with the trajectory's rewards,
    continues and values given, and the paper's horizon and lambda).
- update.json (update_case.py): one small configuration's weights, three
  batches, and for the undelayed agent, Extended at d = 3 and Latent at
  d = 3 three full updates with the reference's random draws: the
  networks' outputs, the RSSM's posteriors and priors, the loss terms, the
  imagined trajectory and its scores, losses, gradient norms, the return
  normaliser, and the parameters' changes after one and three updates.
"""

import importlib
import json
import pathlib
import sys
import types
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

import update_case

jax.config.update("jax_platform_name", "cpu")


def kl_case(nets, nj):
    rng = np.random.default_rng(3)
    # Row scales from near-uniform latents (KL below the free bits) to sharp.
    scales = np.array([0.01, 0.05, 0.3, 1.0, 3.0, 10.0], np.float32)[:, None]
    xs = [(rng.normal(0.0, 1.0, (6, 7)) * scales).astype(np.float32) for _ in range(2)]
    settings = {"stoch": 4, "classes": 5, "unimix": 0.01, "free": 1.0}

    def losses(x_post, x_prior):
        rssm = nets.RSSM(
            deter=8, stoch=settings["stoch"], classes=settings["classes"], unimix=settings["unimix"], name="rssm"
        )
        post = rssm._stats("obs_stats", x_post)
        prior = rssm._stats("img_stats", x_prior)
        free = settings["free"]
        return post["logit"], prior["logit"], rssm.dyn_loss(post, prior, free=free), rssm.rep_loss(post, prior, free=free)

    (post, prior, dyn, rep), state = nj.pure(losses)({}, jax.random.PRNGKey(1), *map(jnp.asarray, xs))
    layer = lambda name: {
        "kernel": [floats(row) for row in np.asarray(state[f"rssm/{name}/kernel"])],
        "bias": floats(state[f"rssm/{name}/bias"]),
    }
    return {
        "settings": settings,
        "x_post": [floats(row) for row in xs[0]],
        "x_prior": [floats(row) for row in xs[1]],
        "post_layer": layer("obs_stats"),
        "prior_layer": layer("img_stats"),
        "post_logit": floats(post),
        "prior_logit": floats(prior),
        "dyn_loss": floats(dyn),
        "rep_loss": floats(rep),
    }


def lambda_case(agent, nj):
    rng = np.random.default_rng(11)
    steps, batch = 6, 5
    reward = rng.normal(0.0, 1.0, (steps, batch)).astype(np.float32)
    # Terminal states among them: a zero continue cuts the return.
    cont = (rng.uniform(size=(steps + 1, batch)) > 0.2).astype(np.float32)
    value = rng.normal(0.0, 3.0, (steps + 1, batch)).astype(np.float32)
    settings = {"horizon": 333, "return_lambda": 0.95}
    # score() reads the rewards from rewfn, the values from net(traj).mean()
    # and the discount from config; the rest of the critic is not needed.
    critic = SimpleNamespace(
        rewfn=lambda traj: jnp.asarray(reward),
        net=lambda traj: SimpleNamespace(mean=lambda: jnp.asarray(value)),
        config=SimpleNamespace(**settings),
        # ninjax scopes a module's methods by its path.
        _path="critic",
    )
    traj = {"action": jnp.zeros((steps + 1, batch, 1)), "cont": jnp.asarray(cont)}
    (_, ret, _), _ = nj.pure(lambda: agent.VFunction.score(critic, traj))({}, jax.random.PRNGKey(0))
    return {
        "settings": settings,
        "reward": [floats(r) for r in reward],
        "cont": [floats(c) for c in cont],
        "value": [floats(v) for v in value],
        "return": [floats(r) for r in np.asarray(ret)],
    }


def load_reference(checkout):
    folder = pathlib.Path(checkout) / "dreamerv3"
    if not (folder / "jaxutils.py").is_file():
        sys.exit(f"{checkout}: no dreamerv3/jaxutils.py here; point at a DelayedDreamer checkout")
    # agent.py imports the reference's `embodied` package as a top-level one.
    sys.path.append(str(folder))
    package = types.ModuleType("reference")
    package.__path__ = [str(folder)]
    sys.modules["reference"] = package
    names = ("jaxutils", "ninjax", "nets", "agent", "behaviors")
    return {name: importlib.import_module(f"reference.{name}") for name in names}


def floats(array):
    return [float(v) for v in np.asarray(array, dtype=np.float32).reshape(-1)]


def symlog_case(ju):
    x = np.array([-1e4, -20.0, -1.0, -1e-3, 0.0, 1e-3, 0.5, 1.0, 20.0, 1e4], np.float32)
    y = np.array([-9.2, -3.0, -1.0, -0.01, 0.0, 0.01, 0.7, 1.0, 3.0, 9.2], np.float32)
    return {
        "x": floats(x),
        "symlog": floats(ju.symlog(jnp.asarray(x))),
        "y": floats(y),
        "symexp": floats(ju.symexp(jnp.asarray(y))),
    }


def two_hot_case(ju):
    rng = np.random.default_rng(17)
    bins, rows = 255, 8
    logits = rng.normal(0.0, 2.0, (rows, bins)).astype(np.float32)
    # Inside the bins, on a bin (0 and the ends), beyond both ends.
    targets = np.array([-3.5e8, -1e4, -7.25, 0.0, 0.7, 12.0, 4.85e8, 1e9], np.float32)
    dist = ju.DiscDist(jnp.asarray(logits), low=-20, high=20)
    return {
        "bins": bins,
        "low": -20.0,
        "high": 20.0,
        "logits": [floats(row) for row in logits],
        "targets": floats(targets),
        "log_prob": floats(dist.log_prob(jnp.asarray(targets))),
        "mean": floats(dist.mean()),
    }


def return_scale_case(ju, nj):
    settings = {"impl": "perc_ema", "decay": 0.99, "max": 1.0, "perclo": 5.0, "perchi": 95.0}
    rng = np.random.default_rng(5)
    scales = [0.5, 40.0, 300.0, 2.0]
    batches = [(rng.normal(10.0 * i, s, 97)).astype(np.float32) for i, s in enumerate(scales)]

    def step(x):
        moments = ju.Moments(**settings, name="retnorm")
        return moments(x)

    pure = nj.pure(step)
    state = {}
    offsets, invscales = [], []
    for batch in batches:
        (offset, invscale), state = pure(state, jax.random.PRNGKey(0), jnp.asarray(batch))
        offsets.append(float(offset))
        invscales.append(float(invscale))
    return {
        "settings": settings,
        "batches": [floats(b) for b in batches],
        "offset": offsets,
        "invscale": invscales,
    }


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    checkout, out = sys.argv[1], pathlib.Path(sys.argv[2])
    ref = load_reference(checkout)
    ju, nj, nets, agent = (ref[name] for name in ("jaxutils", "ninjax", "nets", "agent"))
    golden = {
        "symlog": symlog_case(ju),
        "two_hot": two_hot_case(ju),
        "return_scale": return_scale_case(ju, nj),
        "kl": kl_case(nets, nj),
        "lambda_returns": lambda_case(agent, nj),
    }
    out.mkdir(parents=True, exist_ok=True)
    path = out / "functions.json"
    path.write_text(json.dumps(golden, indent=1) + "\n")
    print(f"wrote {path}")
    # After the functions: the model case patches the reference's samplers.
    ref["embodied"] = importlib.import_module("embodied")
    path = out / "update.json"
    path.write_text(json.dumps(update_case.model_case(ref)) + "\n")
    print(f"wrote {path} ({path.stat().st_size // 1024} KiB)")


if __name__ == "__main__":
    main()
