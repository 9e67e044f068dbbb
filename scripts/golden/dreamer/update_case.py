"""The reference's networks, world-model loss, imagination (undelayed,
Extended, Latent), actor and critic losses and Adam updates on one small
configuration, with its weights and its random draws exported, for
tests/dreamer_golden/ (written to tests/golden/dreamer/update.json by
generate.py).

Weights go from the reference into delaylab: the reference initialises
every network as it does (`winit: normal, fan: avg`), then the three
output layers it starts at zero (reward head, critic, slow critic) are
replaced by small random weights, so that rewards, values, returns and the
slow critic's regulariser are not all zero at the first update. delaylab
loads them by the names below (its parameter paths as burn's module
visitor names them). "rows" and "cols" say how a kernel [in, out] is
rearranged; everything else is copied as it is (the reference's kernels
are [in, out], as burn's Linear weights).

| reference (ninjax path)                    | delaylab (burn path)                          | how |
|--------------------------------------------|-----------------------------------------------|-----|
| wm/enc/mlp/h{i}/kernel, norm/scale, bias   | world_model.encoder.layers.{i}.linear.weight, norm.gamma, beta | as is |
| wm/rssm/img_in/...                         | world_model.rssm.img_in.linear.weight, norm.* | as is (rows: z, then a) |
| wm/rssm/gru/kernel [deter + units, 3 deter]| world_model.rssm.gru.gates.weight             | rows: the reference reads concat(h, x), delaylab concat(x, h) |
| wm/rssm/gru/norm/*                         | world_model.rssm.gru.norm.*                   | as is (columns: reset, candidate, update in both) |
| wm/rssm/img_out/..., img_stats/*           | world_model.rssm.img_out.*, prior_logits.*    | as is |
| wm/rssm/obs_out/..., obs_stats/*           | world_model.rssm.obs_out.*, post_logits.*     | as is (rows: h, then the embedding) |
| wm/rssm/initial                            | world_model.rssm.initial                      | as is |
| wm/dec/mlp/h{i}/..., dist_vector/out/*     | world_model.decoder.body.layers.{i}.*, out.*  | as is |
| wm/rew/h{i}/..., dist_out/out/*            | world_model.reward.body.layers.{i}.*, out.*   | as is |
| wm/cont/h{i}/..., dist_out/out/*           | world_model.cont.body.layers.{i}.*, out.*     | as is |
| .../actor/h{i}/...                         | actor.head.body.layers.{i}.*                  | Extended's h0 rows: the reference flattens the pending actions component-major (a_0[0], a_1[0], .., a_0[1], ..), delaylab time-major (a_0, a_1, ..) and zero-pads to its largest delay |
| .../actor/dist_out/out/*, dist_out/std/*         | actor.head.out.*                              | cols: delaylab's one output layer is [mean | std] |
| task_behavior/critic/net/..., slow/...     | critic.head.*, slow_critic.head.*             | as is |

Random draws: every categorical sample of the RSSM and every action sample
of the actor is replaced (by patching `jaxutils.OneHotDist.sample` and the
actor's Normal) with given numbers, drawn here from numpy and exported in
the order the reference consumes them: a uniform u per latent (the class
is the first whose cumulative probability exceeds u, with the reference's
straight-through gradient), a standard normal per action component (the
action is mean + std * noise, reparameterised). The RSSM and imagination
are unrolled in Python (`unroll: True`) so that each step draws anew.
"""

import base64

import jax
import jax.numpy as jnp
import numpy as np

sg = lambda x: jax.tree_util.tree_map(jax.lax.stop_gradient, x)

SETTINGS = {
    "obs_dim": 5,
    "action_dim": 2,
    "deter": 32,
    "units": 32,
    "layers": 2,
    "stoch": 4,
    "classes": 4,
    "bins": 255,
    "batch": 2,
    "seq_len": 8,
    "horizon": 5,
    "delay": 3,
    "updates": 3,
    # Below the gradient norms of this configuration, so that global-norm
    # clipping is active in every update (the paper's 1000 and 100 are far
    # above them).
    "model_clip": 5.0,
    "actor_critic_clip": 0.02,
}

# What the paper's configs.yaml sets and these tests rely on.
PAPER = {
    "model_lr": 1e-4,
    "model_eps": 1e-8,
    "actor_critic_lr": 3e-5,
    "actor_critic_eps": 1e-5,
    "imag_gamma_horizon": 333,
    "return_lambda": 0.95,
    "slow_critic_fraction": 0.02,
    "actent": 3e-4,
    "dyn_scale": 0.5,
    "rep_scale": 0.1,
    "free": 1.0,
    "unimix": 0.01,
}


def b64(array):
    return base64.b64encode(np.ascontiguousarray(array, dtype="<f4").tobytes()).decode()


def packed(array):
    array = np.asarray(array, np.float32)
    return {"shape": list(array.shape), "f32": b64(array)}


class Draws:
    """The numbers the patched samplers hand out, in the order they ask."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)
        self.reset()

        # ninjax's grad first runs the function once to create missing
        # state and throws the result away: its draws are not recorded.
        self.dry = False

    def reset(self):
        self.uniform, self.normal = [], []

    def next_uniform(self, shape):
        u = self.rng.uniform(size=shape).astype(np.float32)
        if not self.dry:
            self.uniform.append(u)
        return u

    def next_normal(self, shape):
        z = self.rng.normal(size=shape).astype(np.float32)
        if not self.dry:
            self.normal.append(z)
        return z


def patch_samplers(ju, nj, nets, draws):
    def onehot_sample(self, sample_shape=(), seed=None):
        # tfd.Independent asks for one sample, as sample_shape 1.
        assert sample_shape in ((), 1), sample_shape
        probs = self.probs_parameter()
        if sample_shape == 1:
            probs = probs[None]
        u = draws.next_uniform(probs.shape[:-1])
        classes = probs.shape[-1]
        index = (jnp.cumsum(sg(probs), -1) <= u[..., None]).sum(-1)
        index = jnp.minimum(index, classes - 1)
        sample = jax.nn.one_hot(index, classes, dtype=probs.dtype)
        return sg(sample) + (probs - sg(probs))

    ju.OneHotDist.sample = onehot_sample

    inner = nets.Dist.inner

    def dist_inner(self, inputs):
        dist = inner(self, inputs)
        if self._dist == "normal":
            normal = dist.distribution

            def sample(sample_shape=(), seed=None):
                assert sample_shape == (), sample_shape
                z = draws.next_normal(normal.loc.shape)
                return normal.loc + normal.scale * z

            dist.sample = sample
        return dist

    nets.Dist.inner = dist_inner

    prerun = nj._prerun

    def dry_prerun(*args, **kwargs):
        draws.dry = True
        try:
            return prerun(*args, **kwargs)
        finally:
            draws.dry = False

    nj._prerun = dry_prerun


def variant_config(embodied, agent, name):
    s = SETTINGS
    config = embodied.Config(agent.Agent.configs["defaults"])
    mlp = {"layers": s["layers"], "units": s["units"]}
    update = {
        "jax.precision": "float32",
        "rssm.deter": s["deter"],
        "rssm.units": s["units"],
        "rssm.stoch": s["stoch"],
        "rssm.classes": s["classes"],
        "rssm.unroll": True,
        "imag_unroll": True,
        "imag_horizon": s["horizon"],
        "batch_size": s["batch"],
        "batch_length": s["seq_len"],
        "model_opt.clip": s["model_clip"],
        "actor_opt.clip": s["actor_critic_clip"],
        "critic_opt.clip": s["actor_critic_clip"],
        "delay.delay_length": s["delay"],
    }
    for part in ("encoder", "decoder"):
        update.update({
            f"{part}.mlp_layers": s["layers"],
            f"{part}.mlp_units": s["units"],
            f"{part}.mlp_keys": "vector",
            f"{part}.cnn_keys": "$^",
        })
    for part in ("reward_head", "cont_head", "actor", "critic"):
        update.update({f"{part}.{k}": v for k, v in mlp.items()})
    if name == "extended":
        update.update({"task_behavior": "GreedyDelayed", "delay.delayed_actor": "extended_state_mlp"})
    elif name == "latent":
        update.update({"delay.delayed_training": True})
    config = config.update(update)
    for key, want in [
        ("model_opt.lr", PAPER["model_lr"]),
        ("model_opt.eps", PAPER["model_eps"]),
        ("actor_opt.lr", PAPER["actor_critic_lr"]),
        ("actor_opt.eps", PAPER["actor_critic_eps"]),
        ("critic_opt.lr", PAPER["actor_critic_lr"]),
        ("horizon", PAPER["imag_gamma_horizon"]),
        ("return_lambda", PAPER["return_lambda"]),
        ("slow_critic_fraction", PAPER["slow_critic_fraction"]),
        ("actent", PAPER["actent"]),
        ("loss_scales.dyn", PAPER["dyn_scale"]),
        ("loss_scales.rep", PAPER["rep_scale"]),
        ("rssm.unimix", PAPER["unimix"]),
    ]:
        node = config
        for part in key.split("."):
            node = node[part]
        assert float(node) == want, (key, node, want)
    return config


def batches(count):
    """Replayed sequences as the reference's replay hands them out, with
    an episode that ends (terminal) and a new one that starts inside a
    sequence; `action_next` holds the d actions executed from each step
    on (a_t .. a_{t+d-1}), as the delayed runs store them."""
    s = SETTINGS
    b, t, d, a = s["batch"], s["seq_len"], s["delay"], s["action_dim"]
    out = []
    for k in range(count):
        rng = np.random.default_rng(100 + k)
        action = rng.uniform(-1, 1, (b, t + d, a)).astype(np.float32)
        is_first = np.zeros((b, t), bool)
        is_terminal = np.zeros((b, t), bool)
        is_first[:, 0] = True
        is_terminal[1, 3 + k % 2] = True
        is_first[1, 4 + k % 2] = True
        out.append({
            "vector": (rng.normal(0, 2, (b, t, s["obs_dim"]))).astype(np.float32),
            "action": action[:, :t],
            "reward": rng.normal(0, 1.5, (b, t)).astype(np.float32),
            "is_first": is_first,
            "is_last": is_terminal.copy(),
            "is_terminal": is_terminal,
            "action_next": np.stack([action[:, i:i + t] for i in range(d)], 2),
        })
    return out


def spaces(embodied, sizes):
    """The reference's observation and action spaces: a vector of
    `obs_dim` values and `action_dim` actions in [-1, 1]."""
    obs_space = {
        "vector": embodied.Space(np.float32, (sizes["obs_dim"],)),
        "reward": embodied.Space(np.float32),
        "is_first": embodied.Space(bool),
        "is_last": embodied.Space(bool),
        "is_terminal": embodied.Space(bool),
    }
    act_space = {"action": embodied.Space(np.float32, (sizes["action_dim"],), -1, 1)}
    return obs_space, act_space


class Run:
    """One variant of the reference agent: its world model and behaviour,
    and the glue of `Agent.train` (preprocess, world-model update, starts
    from the posteriors, the strategy's imagination, behaviour update)."""

    def __init__(self, ref, name):
        self.ref, self.name = ref, name
        embodied = ref["embodied"]
        agent, behaviors = ref["agent"], ref["behaviors"]
        s = SETTINGS
        self.config = variant_config(embodied, agent, name)
        obs_space, act_space = spaces(embodied, s)
        self.wm = agent.WorldModel(obs_space, act_space, self.config, name="wm")
        behavior = getattr(behaviors, self.config.task_behavior)
        self.behavior = behavior(self.wm, act_space["action"], self.config, name="task_behavior")
        imagine = {"undelayed": "imagine", "extended": "imagine_delayed_extended", "latent": "imagine_delayed"}
        self.imagine = getattr(self.wm, imagine[name])
        self.scores = []

    def start(self, data):
        data = self.wm.preprocess(data)
        return data

    def init(self, data):
        """Creates every parameter (without changing any)."""
        data = self.wm.preprocess(data)
        state = self.wm.initial(SETTINGS["batch"])
        _, (_, outs, _) = self.wm.loss(data, state)
        start = self.starts(data, outs)
        ac = self.behavior.ac
        policy = lambda s: ac.actor(sg(s)).sample(seed=None)
        traj = self.imagine(policy, start, SETTINGS["horizon"])
        ac.loss(traj)
        critic = ac.critics["extr"]
        critic.loss(traj, critic.score(traj)[1])

    def starts(self, data, outs):
        context = {**data, **outs["post"]}
        return jax.tree_util.tree_map(lambda x: x.reshape([-1] + list(x.shape[2:])), context)

    def train(self, data):
        data = self.wm.preprocess(data)
        state = self.wm.initial(SETTINGS["batch"])
        _, outs, metrics = self.wm.train(data, state)
        traj, mets = self.behavior.train(self.imagine, self.starts(data, outs), data)
        metrics.update(mets)
        return metrics, outs, traj

    def decode(self, post):
        """Decoder, reward and continue heads on given posteriors."""
        heads = self.wm.heads
        return (
            heads["decoder"](post)["vector"].mode(),
            heads["reward"](post).mean(),
            heads["cont"](post).mean(),
        )


def recording_scores(agent, runs, draws):
    """VFunction.score, keeping what it returns outside differentiation
    and outside ninjax's dry runs (the critic's target: rewards, lambda
    returns, values)."""
    score = agent.VFunction.score

    def recorded(self, traj, actor=None):
        out = score(self, traj, actor)
        if not draws.dry and not isinstance(out[1], jax.core.Tracer):
            runs[-1].scores.append([np.asarray(x) for x in out])
        return out

    agent.VFunction.score = recorded


def perturb_zero_heads(state, rng):
    """The output layers the reference starts at zero get small random
    weights (the slow critic other ones than the critic)."""
    state = dict(state)
    for key in list(state):
        if key.endswith(("rew/dist_out/out/kernel", "critic/net/dist_out/out/kernel", "critic/slow/dist_out/out/kernel")):
            assert not np.any(np.asarray(state[key])), key
            state[key] = jnp.asarray(rng.normal(0, 0.05, state[key].shape).astype(np.float32))
        if key.endswith(("rew/dist_out/out/bias", "critic/net/dist_out/out/bias", "critic/slow/dist_out/out/bias")):
            state[key] = jnp.asarray(rng.normal(0, 0.05, state[key].shape).astype(np.float32))
    return state


def is_param(key):
    return not any(part in key for part in ("_opt/", "retnorm", "updater", "/updates"))


def delta_summary(before, after):
    """Per parameter tensor: the change's sum, sum of magnitudes, L2 norm and
    16 of its entries (evenly spaced)."""
    out = {}
    for key in sorted(before):
        if not is_param(key):
            continue
        delta = (np.asarray(after[key], np.float64) - np.asarray(before[key], np.float64)).reshape(-1)
        picks = np.linspace(0, delta.size - 1, min(16, delta.size)).round().astype(int)
        out[key] = {
            "sum": float(delta.sum()),
            "abs_sum": float(np.abs(delta).sum()),
            "l2": float(np.sqrt((delta ** 2).sum())),
            "at": [int(i) for i in picks],
            "values": [float(delta[i]) for i in picks],
        }
    return out


def model_case(ref):
    ju, nj, nets, agent = ref["jaxutils"], ref["ninjax"], ref["nets"], ref["agent"]
    draws = Draws(7)
    ref["draws"] = draws
    patch_samplers(ju, nj, nets, draws)
    runs = []
    recording_scores(agent, runs, draws)
    data = batches(SETTINGS["updates"])
    key = jax.random.PRNGKey(0)

    # The undelayed variant creates the weights that every variant starts
    # from; Extended's actor (which reads the pending actions) its own.
    shared = None
    out = {"settings": SETTINGS, "paper": PAPER, "batches": [], "weights": {}, "variants": {}}
    for k, batch in enumerate(data):
        out["batches"].append({
            name: packed(np.asarray(value, np.float32)) for name, value in batch.items() if name != "is_last"
        })
    for name in ("undelayed", "extended", "latent"):
        run = Run(ref, name)
        runs.append(run)
        _, state = nj.pure(run.init)({}, key, data[0])
        state = {k: v for k, v in state.items() if is_param(k)}
        if shared is None:
            shared = perturb_zero_heads(state, np.random.default_rng(9))
        for k in state:
            if k in shared and shared[k].shape == state[k].shape:
                state[k] = shared[k]
            else:
                # Extended's first actor layer reads the pending actions too.
                out["weights"][f"{name}:{k}"] = packed(state[k])
        draws.reset()
        variant = {"updates": []}
        before = dict(state)
        first = dict(state)
        for k, batch in enumerate(data):
            draws.reset()
            run.scores = []
            (metrics, outs, traj), state = nj.pure(run.train)(state, key, batch)
            update = {
                "uniform": [packed(u) for u in draws.uniform],
                "normal": [packed(z) for z in draws.normal],
                "metrics": {
                    m: float(metrics[m])
                    for m in sorted(metrics)
                    if np.ndim(metrics[m]) == 0 and not m.endswith(("_std", "_max", "_min", "_mag", "_rate"))
                },
                "retnorm": {
                    part: float(state[f"task_behavior/ac/retnorm_extr/{part}/value"]) for part in ("low", "high")
                },
            }
            if k == 0:
                heads = nj.pure(run.decode)(before, key, outs["post"])[0]
                rew, ret, base = run.scores[0]
                update.update({
                    "embed": packed(outs["embed"]),
                    "post_deter": packed(outs["post"]["deter"]),
                    "post_logit": packed(outs["post"]["logit"]),
                    "post_stoch": packed(outs["post"]["stoch"]),
                    "prior_logit": packed(outs["prior"]["logit"]),
                    "losses": {
                        l: packed(outs[f"{l}_loss"]) for l in ("vector", "reward", "cont", "dyn", "rep")
                    },
                    "decoder": packed(heads[0]),
                    "reward_mean": packed(heads[1]),
                    "cont_mean": packed(heads[2]),
                    "traj": {
                        "deter": packed(traj["deter"]),
                        "stoch": packed(traj["stoch"]),
                        "action": packed(traj["action"]),
                        "cont": packed(traj["cont"]),
                        "weight": packed(traj["weight"]),
                        "reward": packed(rew),
                        "return": packed(ret),
                        "value": packed(base),
                    },
                })
            if k in (0, SETTINGS["updates"] - 1):
                update["delta"] = delta_summary(first, state)
            variant["updates"].append(update)
        out["variants"][name] = variant
    out["weights"].update({k: packed(v) for k, v in sorted(shared.items())})
    out["small_forward"] = small_forward_case(ref)
    return out


# The paper's `small` world model (configs.yaml `small`, with the
# reference's vector encoder and decoder of 5 x 1024), for a forward pass.
SMALL = {
    "obs_dim": 17,
    "action_dim": 6,
    "deter": 512,
    "units": 512,
    "layers": 2,
    "stoch": 32,
    "classes": 32,
    "encoder_units": 1024,
    "encoder_layers": 5,
    "batch": 2,
    "seq_len": 3,
}


def formula_weights(key, shape):
    """Weights both sides compute from a parameter's reference name and
    shape (its full weights would not fit a golden file): a sine over the
    flat index, scaled by the fan-in for kernels."""
    i = np.arange(int(np.prod(shape)), dtype=np.float64)
    if key.endswith("/kernel"):
        values = np.sqrt(3.0 / shape[0]) * np.sin(0.618 * i + 0.1 * shape[0])
    elif key.endswith("/norm/scale"):
        values = 1.0 + 0.2 * np.sin(1.3 * i)
    elif key.endswith("/initial"):
        values = 0.5 * np.sin(0.3 * i)
    else:  # biases, of layers and of norms
        values = 0.1 * np.sin(2.1 * i + 0.5)
    return jnp.asarray(values.astype(np.float32).reshape(shape))


def small_forward_case(ref):
    """The small world model's encoder, posterior and prior steps over
    sequences with a reset, and heads, with formula weights."""
    embodied, agent, nj = ref["embodied"], ref["agent"], ref["ninjax"]
    s = SMALL
    config = embodied.Config(agent.Agent.configs["defaults"])
    small = agent.Agent.configs["small"]
    config = config.update(small).update({
        "jax.precision": "float32",
        "rssm.unroll": True,
        "encoder.mlp_keys": "vector",
        "encoder.cnn_keys": "$^",
        "decoder.mlp_keys": "vector",
        "decoder.cnn_keys": "$^",
    })
    for key, want in [("rssm.deter", "deter"), ("rssm.units", "units"), ("rssm.stoch", "stoch"),
                      ("rssm.classes", "classes"), ("encoder.mlp_units", "encoder_units"),
                      ("encoder.mlp_layers", "encoder_layers"), ("decoder.mlp_units", "encoder_units"),
                      ("decoder.mlp_layers", "encoder_layers"), ("reward_head.layers", "layers"),
                      ("reward_head.units", "units"), ("cont_head.units", "units")]:
        node = config
        for part in key.split("."):
            node = node[part]
        assert node == s[want], (key, node, s[want])
    obs_space, act_space = spaces(embodied, s)
    wm = agent.WorldModel(obs_space, act_space, config, name="wm")
    b, t = s["batch"], s["seq_len"]
    rng = np.random.default_rng(21)
    is_first = np.zeros((b, t), bool)
    is_first[:, 0] = True
    is_first[1, 2] = True
    data = {
        "vector": rng.normal(0, 2, (b, t, s["obs_dim"])).astype(np.float32),
        # Beyond [-1, 1] too: the RSSM clips its actions.
        "action": rng.uniform(-1.5, 1.5, (b, t, s["action_dim"])).astype(np.float32),
        "reward": np.zeros((b, t), np.float32),
        "is_first": is_first,
        "is_last": np.zeros((b, t), bool),
        "is_terminal": np.zeros((b, t), bool),
    }

    def forward(data):
        data = wm.preprocess(data)
        _, (_, outs, _) = wm.loss(data, wm.initial(b))
        heads = wm.heads
        post = outs["post"]
        return outs, heads["decoder"](post)["vector"].mode(), heads["reward"](post).mean(), heads["cont"](post).mean()

    key = jax.random.PRNGKey(0)
    _, state = nj.pure(forward)({}, key, data)
    state = {k: formula_weights(k, v.shape) for k, v in state.items() if is_param(k)}
    draws = ref["draws"]
    draws.reset()
    (outs, decoded, reward, cont), _ = nj.pure(forward)(state, key, data)
    return {
        "settings": s,
        "shapes": {k: list(v.shape) for k, v in sorted(state.items())},
        "batch": {name: packed(np.asarray(v, np.float32)) for name, v in data.items() if name in ("vector", "action", "is_first")},
        "uniform": [packed(u) for u in draws.uniform],
        "embed": packed(outs["embed"]),
        "post_deter": packed(outs["post"]["deter"]),
        "post_logit": packed(outs["post"]["logit"]),
        "prior_logit": packed(outs["prior"]["logit"]),
        "post_stoch": packed(outs["post"]["stoch"]),
        "decoder": packed(decoded),
        "reward_mean": packed(reward),
        "cont_mean": packed(cont),
    }
