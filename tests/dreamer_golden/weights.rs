//! The small configuration of `update.json`, its agents with the
//! reference's initial weights, its batches and its random draws.
//!
//! Each of our parameters (a burn path, as its module visitor names it)
//! comes from a reference parameter (a ninjax path) by [`reference_name`]
//! and [`index_map`]: the table in `scripts/golden/dreamer/update_case.py`.

use std::collections::{HashMap, HashSet};

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use delaylab::agent::imagine::ImaginationNoise;
use delaylab::agent::{Agent, AgentNets, Shape, UpdateNoise};
use delaylab::model::world_model::ObserveNoise;
use delaylab::model::{ModelConfig, Preset};
use delaylab::replay::Batch;
use delaylab::strategy::Strategy;
use serde_json::Value;

use crate::golden::Packed;

/// One of the three agents the reference trained.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variant {
    pub name: &'static str,
    pub strategy: Strategy,
    /// The largest delay our networks are built for: Extended's is one
    /// more than the reference's d, so that its actor's input is padded.
    pub max_delay: usize,
    /// d: the pending actions of the batch and of imagination.
    pub delay: usize,
}

pub const UNDELAYED: Variant = Variant {
    name: "undelayed",
    strategy: Strategy::Agnostic,
    max_delay: 0,
    delay: 0,
};
pub const EXTENDED: Variant = Variant {
    name: "extended",
    strategy: Strategy::Extended,
    max_delay: 4,
    delay: 3,
};
pub const LATENT: Variant = Variant {
    name: "latent",
    strategy: Strategy::Latent,
    max_delay: 3,
    delay: 3,
};

/// The sizes a parameter's mapping depends on.
#[derive(Clone, Copy, Debug)]
pub struct Sizes {
    pub deter: usize,
    pub units: usize,
    pub features: usize,
    pub action_dim: usize,
}

impl Sizes {
    pub fn of(settings: &Value) -> Self {
        let s = |name: &str| settings[name].as_u64().unwrap_or_else(|| panic!("settings.{name}")) as usize;
        Self {
            deter: s("deter"),
            units: s("units"),
            features: s("deter") + s("stoch") * s("classes"),
            action_dim: s("action_dim"),
        }
    }
}

/// `update.json` and what is read from it.
pub struct Case {
    pub golden: Value,
    pub weights: HashMap<String, Packed>,
    pub device: Device,
}

pub fn setting(golden: &Value, name: &str) -> usize {
    golden["settings"][name]
        .as_u64()
        .unwrap_or_else(|| panic!("settings.{name}")) as usize
}

impl Case {
    pub fn load() -> Self {
        let golden = crate::golden::load("update.json");
        let weights = golden["weights"]
            .as_object()
            .expect("weights")
            .iter()
            .map(|(k, v)| (k.clone(), Packed::of(v)))
            .collect();
        Self {
            golden,
            weights,
            device: Device::flex().autodiff(),
        }
    }

    pub fn setting(&self, name: &str) -> usize {
        setting(&self.golden, name)
    }

    /// The reference's settings in our configuration: the paper's `small`
    /// preset at the golden sizes (the preset's learning rates, epsilons,
    /// discount, lambda, KL scales, free bits, unimix, entropy scale and
    /// slow-critic mix are checked against the reference's).
    pub fn config(&self) -> ModelConfig {
        let g = &self.golden;
        let paper = &g["paper"];
        let small = Preset::Small.config();
        let f = |name: &str| paper[name].as_f64().unwrap_or_else(|| panic!("paper.{name}"));
        for (ours, theirs) in [
            (small.model_lr, f("model_lr")),
            (small.model_eps, f("model_eps")),
            (small.actor_critic_lr, f("actor_critic_lr")),
            (small.actor_critic_eps, f("actor_critic_eps")),
            (small.gamma, 1.0 - 1.0 / f("imag_gamma_horizon")),
            (small.lambda, f("return_lambda")),
            (small.slow_critic_mix, f("slow_critic_fraction")),
            (small.actor_entropy, f("actent")),
            (small.kl_dynamics_scale, f("dyn_scale")),
            (small.kl_representation_scale, f("rep_scale")),
            (small.free_bits, f("free")),
            (small.unimix, f("unimix")),
        ] {
            assert_eq!(ours, theirs, "the small preset against the reference's configs.yaml");
        }
        assert_eq!(small.critic_lr, None);
        let s = |name: &str| self.setting(name);
        let clip = |name: &str| g["settings"][name].as_f64().unwrap();
        ModelConfig {
            deter: s("deter"),
            units: s("units"),
            layers: s("layers"),
            stoch: s("stoch"),
            classes: s("classes"),
            encoder_units: s("units"),
            encoder_layers: s("layers"),
            bins: s("bins"),
            horizon: s("horizon"),
            imagination_starts: None,
            model_clip: clip("model_clip"),
            actor_critic_clip: clip("actor_critic_clip"),
            ..small
        }
    }

    /// Our agent for `variant`, with the reference's initial weights.
    pub fn agent(&self, variant: Variant) -> Agent {
        let shape = Shape {
            obs_dim: self.setting("obs_dim"),
            frame: None,
            action_dim: self.setting("action_dim"),
            strategy: variant.strategy,
            max_delay: variant.max_delay,
        };
        let config = self.config();
        let nets = AgentNets::new(&config, shape, 1, &self.device);
        let nets = self.load_weights(nets, variant);
        let mut agent = Agent::from_parts(config, shape, variant.delay, nets, 1, &self.device);
        // One part: the reference sums each loss in one piece.
        agent.update_parts = 1;
        agent
    }

    pub fn sizes(&self) -> Sizes {
        Sizes::of(&self.golden["settings"])
    }

    fn load_weights(&self, nets: AgentNets, variant: Variant) -> AgentNets {
        let (nets, used) = load(nets, "", self.sizes(), variant, &|key| {
            self.weights.get(key).map(|w| w.values.clone())
        });
        for key in self.weights.keys() {
            let extended_only = key.starts_with("extended:");
            let wanted = if extended_only {
                variant == EXTENDED
            } else {
                !(variant == EXTENDED && key == "task_behavior/ac/actor/h0/kernel")
            };
            assert!(!wanted || used.contains(key), "{key} of the reference is not loaded");
        }
        nets
    }

    /// Update `k`'s batch as our replay hands it out.
    pub fn batch(&self, k: usize, variant: Variant) -> Batch {
        let b = &self.golden["batches"][k];
        let get = |name: &str| Packed::of(&b[name]).values;
        let (batch, seq_len) = (self.setting("batch"), self.setting("seq_len"));
        let action_dim = self.setting("action_dim");
        let d = variant.delay;
        let steps = batch * seq_len;
        // The reference's action_next is [B, T, d_ref, A]: keep our d.
        let d_ref = self.setting("delay");
        let next = get("action_next");
        let mut action_next = Vec::with_capacity(steps * d * action_dim);
        for step in 0..steps {
            action_next.extend_from_slice(&next[step * d_ref * action_dim..][..d * action_dim]);
        }
        let is_terminal = get("is_terminal");
        Batch {
            batch,
            seq_len,
            obs_dim: self.setting("obs_dim"),
            frame_len: 0,
            action_dim,
            max_delay: d,
            obs: get("vector"),
            frames: Vec::new(),
            action: get("action"),
            reward: get("reward"),
            is_first: get("is_first"),
            is_last: is_terminal.clone(),
            is_terminal,
            action_next,
            delay: vec![d as u32; steps],
            time: (0..steps as u64).collect(),
            stream: vec![0; batch],
            start: vec![0; batch],
        }
    }

    /// The reference's draws of update `k` for `variant`, in our order.
    pub fn noise(&self, k: usize, variant: Variant) -> UpdateNoise {
        let update = &self.golden["variants"][variant.name]["updates"][k];
        let uniform: Vec<Packed> = update["uniform"].as_array().unwrap().iter().map(Packed::of).collect();
        let normal: Vec<Packed> = update["normal"].as_array().unwrap().iter().map(Packed::of).collect();
        let (b, t) = (self.setting("batch"), self.setting("seq_len"));
        let (stoch, action_dim) = (self.setting("stoch"), self.setting("action_dim"));
        let horizon = self.setting("horizon");
        let n = b * t;
        // The world model: per step the prior's draws, then the posterior's.
        let mut observe = Vec::with_capacity(t * b * 2 * stoch);
        for step in 0..t {
            let (prior, post) = (&uniform[2 * step].values, &uniform[2 * step + 1].values);
            for row in 0..b {
                observe.extend_from_slice(&prior[row * stoch..][..stoch]);
                observe.extend_from_slice(&post[row * stoch..][..stoch]);
            }
        }
        let mut rest = uniform[2 * t..].iter();
        let rolled = if variant == LATENT { variant.delay } else { 0 };
        let roll: Vec<Tensor<2>> = rest
            .by_ref()
            .take(rolled)
            .map(|u| self.time_major(&u.values, stoch, [n, stoch]))
            .collect();
        let steps = horizon + if variant == EXTENDED { variant.delay } else { 0 };
        let latents: Vec<f32> = rest
            .by_ref()
            .take(steps)
            .flat_map(|u| reorder_rows(&u.values, stoch, b, t))
            .collect();
        assert_eq!(rest.count(), 0, "every latent draw is used");
        // The reference samples an action in every state it reaches (one
        // more than imagination executes, and d more for Extended); ours
        // draws the H that are executed, the first H of its.
        assert!(normal.len() > horizon);
        let actions: Vec<f32> = normal[..horizon]
            .iter()
            .flat_map(|z| reorder_rows(&z.values, action_dim, b, t))
            .collect();
        let d = &self.device;
        UpdateNoise {
            observe: Some(ObserveNoise::new(Tensor::from_data(
                TensorData::new(observe, [t, b, 2 * stoch]),
                d,
            ))),
            roll: (variant == LATENT).then_some(roll),
            imagination: Some(ImaginationNoise::new(
                Tensor::from_data(TensorData::new(actions, [horizon, n, action_dim]), d),
                Tensor::from_data(TensorData::new(latents, [steps, n, stoch]), d),
            )),
        }
    }

    /// Rows of the reference's starts (batch-major: sequence i, step s at
    /// row i T + s) in our order (time-major: s B + i), `width` values each.
    pub fn time_major(&self, values: &[f32], width: usize, shape: [usize; 2]) -> Tensor<2> {
        let out = reorder_rows(values, width, self.setting("batch"), self.setting("seq_len"));
        Tensor::from_data(TensorData::new(out, shape), &self.device)
    }
}

/// Batch-major rows (i T + s) in time-major order (s B + i).
pub fn reorder_rows(values: &[f32], width: usize, b: usize, t: usize) -> Vec<f32> {
    assert_eq!(values.len(), b * t * width);
    let mut out = Vec::with_capacity(values.len());
    for s in 0..t {
        for i in 0..b {
            out.extend_from_slice(&values[(i * t + s) * width..][..width]);
        }
    }
    out
}

/// The reference's name of our parameter at `path`, and the name of its
/// output layer's distribution.
pub fn reference_name(path: &str) -> String {
    let prefixes = [
        ("world_model.encoder.", "wm/enc/mlp/", ""),
        ("world_model.rssm.", "wm/rssm/", ""),
        ("world_model.decoder.", "wm/dec/mlp/", "dist_vector/out"),
        ("world_model.reward.", "wm/rew/", "dist_out/out"),
        ("world_model.cont.", "wm/cont/", "dist_out/out"),
        ("actor.head.", "task_behavior/ac/actor/", "dist_out/out"),
        ("critic.head.", "task_behavior/critic/net/", "dist_out/out"),
        ("slow_critic.head.", "task_behavior/critic/slow/", "dist_out/out"),
    ];
    let (ours, theirs, out) = prefixes
        .iter()
        .find(|(ours, _, _)| path.starts_with(ours))
        .unwrap_or_else(|| panic!("{path}: no reference counterpart"));
    let mut parts: Vec<String> = Vec::new();
    let mut tokens = path[ours.len()..].split('.');
    while let Some(token) = tokens.next() {
        match token {
            "body" | "linear" | "gates" => {}
            "layers" => parts.push(format!("h{}", tokens.next().expect("a layer index"))),
            "weight" => parts.push("kernel".into()),
            "gamma" => parts.push("scale".into()),
            "beta" => parts.push("bias".into()),
            "prior_logits" => parts.push("img_stats".into()),
            "post_logits" => parts.push("obs_stats".into()),
            "out" => parts.push((*out).into()),
            other => parts.push(other.into()),
        }
    }
    format!("{theirs}{}", parts.join("/"))
}

/// For each value of our parameter at `path` (shape `shape`), the
/// reference's parameter and index it is, or `None` for the values the
/// reference does not have (Extended's padding).
pub fn index_map(path: &str, shape: &[usize], variant: Variant, sizes: Sizes) -> Vec<Option<(String, usize)>> {
    let name = reference_name(path);
    let count: usize = shape.iter().product();
    let plain = |key: &str| (0..count).map(|i| Some((key.to_string(), i))).collect();
    let Sizes {
        deter,
        units,
        features,
        action_dim,
    } = sizes;
    if name == "wm/rssm/gru/kernel" {
        // Ours reads concat(x, h), the reference concat(h, x).
        let cols = shape[1];
        return (0..count)
            .map(|i| {
                let (row, col) = (i / cols, i % cols);
                let theirs = if row < units { deter + row } else { row - units };
                Some((name.clone(), theirs * cols + col))
            })
            .collect();
    }
    if path.starts_with("actor.head.out.") {
        // One output layer [mean | std] here, two there.
        let cols = shape[shape.len() - 1];
        let a = action_dim;
        assert_eq!(cols, 2 * a);
        let kind = if path.ends_with("weight") { "kernel" } else { "bias" };
        return (0..count)
            .map(|i| {
                let (row, col) = (i / cols, i % cols);
                let (part, col) = if col < a { ("out", col) } else { ("std", col - a) };
                Some((format!("task_behavior/ac/actor/dist_out/{part}/{kind}"), row * a + col))
            })
            .collect();
    }
    if variant == EXTENDED && name == "task_behavior/ac/actor/h0/kernel" {
        // The features, then the pending actions: time-major and padded to
        // our largest delay here, component-major (a_0[0], a_1[0], ..)
        // there.
        let key = format!("extended:{name}");
        let d = variant.delay;
        let cols = shape[1];
        return (0..count)
            .map(|i| {
                let (row, col) = (i / cols, i % cols);
                if row < features {
                    return Some((key.clone(), row * cols + col));
                }
                let (k, c) = ((row - features) / action_dim, (row - features) % action_dim);
                (k < d).then(|| (key.clone(), (features + c * d + k) * cols + col))
            })
            .collect();
    }
    plain(&name)
}

/// `module` with every float parameter replaced by the reference's values
/// (`source(key)`: a reference parameter, flattened, or `None` where there
/// is none); `prefix` is the module's path in the agent's networks (empty
/// for them, "world_model" for a world model alone). Returns the module and
/// the reference parameters read.
pub fn load<M: Module>(
    module: M,
    prefix: &str,
    sizes: Sizes,
    variant: Variant,
    source: &dyn Fn(&str) -> Option<Vec<f32>>,
) -> (M, HashSet<String>) {
    let mut loader = Loader {
        sizes,
        variant,
        source,
        cache: HashMap::new(),
        path: if prefix.is_empty() {
            Vec::new()
        } else {
            vec![prefix.to_string()]
        },
        used: HashSet::new(),
    };
    let module = module.map(&mut loader);
    (module, loader.used)
}

struct Loader<'a> {
    sizes: Sizes,
    variant: Variant,
    source: &'a dyn Fn(&str) -> Option<Vec<f32>>,
    cache: HashMap<String, Vec<f32>>,
    path: Vec<String>,
    used: HashSet<String>,
}

impl ModuleMapper for Loader<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let path = self.path.join(".");
        param.map(|old| {
            let shape = old.dims();
            let mut values = old.clone().into_data().try_to_vec::<f32>().unwrap();
            for (i, place) in index_map(&path, &shape, self.variant, self.sizes)
                .into_iter()
                .enumerate()
            {
                if let Some((key, j)) = place {
                    if !self.cache.contains_key(&key) {
                        let weights =
                            (self.source)(&key).unwrap_or_else(|| panic!("{path}: the reference has no {key}"));
                        self.cache.insert(key.clone(), weights);
                    }
                    values[i] = self.cache[&key][j];
                    self.used.insert(key);
                }
            }
            let device = old.device();
            let new = Tensor::from_data(TensorData::new(values, shape), &device);
            if old.is_require_grad() { new.require_grad() } else { new }
        })
    }
}

/// Every float parameter of a module by its path, flattened.
pub fn parameters<M: Module>(module: &M) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    struct Collect {
        path: Vec<String>,
        out: Vec<(String, Vec<usize>, Vec<f32>)>,
    }
    impl ModuleVisitor for Collect {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let t = param.val();
            self.out.push((
                self.path.join("."),
                t.dims().to_vec(),
                t.into_data().try_to_vec::<f32>().unwrap(),
            ));
        }
    }
    let mut collect = Collect {
        path: Vec::new(),
        out: Vec::new(),
    };
    module.visit(&mut collect);
    collect.out
}
