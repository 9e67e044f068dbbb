//! Looking inside the world model while an episode plays: the posterior
//! latents of every step (filtered from the observations the agent gets,
//! undelayed), and open-loop imaginations from the latent of a delivered
//! observation, which can be set against those posteriors and against the
//! observations that actually came.
//!
//! An imagination from o_s runs L steps: through the actions executed
//! since (the pending ones, when s is the newest delivered observation),
//! then on with the actor, which picks actions the way the acting strategy
//! does ([`Strategy::pending_use`]): at imagined step j the delivered
//! observation is d steps back, and the states and actions in between are
//! the imagined ones (Latent and Agnostic read the imagined state itself,
//! Memoryless the state d steps earlier, Extended that state and the d
//! actions in between). Latents take the mode of each categorical rather
//! than a sample, so that one imagination is one point prediction.

use burn::tensor::{Device, Tensor, TensorData};

use super::{ActingNets, AgentNets, Shape};
use crate::model::rssm::LatentState;
use crate::strategy::{PendingUse, Strategy};

/// One imagination set against what happened.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LatentTrace {
    /// s: the time of the observation it starts from.
    pub anchor: usize,
    /// The time it was computed at.
    pub present: usize,
    /// How many of its steps ran on executed actions (the rest on the
    /// actor's).
    pub executed: usize,
    /// Decoded observations of the imagined latents at s+1 .. s+L.
    pub imagined: Vec<Vec<f32>>,
    /// The observations o_{s+1} .. o_{s+L} where they have come (s+k <= present).
    pub truth: Vec<Option<Vec<f32>>>,
    /// Root-mean-square distance between the imagined deterministic state
    /// and the posterior's, per step, where the posterior exists.
    pub latent_error: Vec<Option<f32>>,
    /// Root-mean-square error of the decoded observation, per step.
    pub obs_error: Vec<Option<f32>>,
}

/// The world model of a loaded agent, following one episode.
pub struct LatentProbe {
    nets: ActingNets,
    posteriors: Vec<LatentState>,
    observations: Vec<Vec<f32>>,
    actions: Vec<Vec<f32>>,
    /// Per imagination step k (1-based at index k-1): the sum and count of
    /// the observation error over the episode's imaginations.
    error_sums: Vec<(f64, usize)>,
}

impl LatentProbe {
    pub fn new(nets: &AgentNets, shape: Shape, strategy: Strategy, device: &Device) -> Self {
        Self {
            nets: ActingNets::new(nets, shape, strategy, device),
            posteriors: Vec::new(),
            observations: Vec::new(),
            actions: Vec::new(),
            error_sums: Vec::new(),
        }
    }

    fn row(&self, values: &[f32]) -> Tensor<2> {
        Tensor::from_data(TensorData::new(values.to_vec(), [1, values.len()]), &self.nets.device)
    }

    /// The state with each latent at its most likely class.
    fn at_mode(&self, mut state: LatentState) -> LatentState {
        let [b, stoch, classes] = state.probs.dims();
        state.stoch = state
            .probs
            .clone()
            .argmax(2)
            .reshape([b * stoch])
            .one_hot::<2>(classes)
            .float()
            .reshape([b, stoch * classes]);
        state
    }

    fn observe(&mut self, previous_action: Option<&[f32]>, obs: &[f32]) {
        let start = previous_action.is_none();
        let state = self
            .posteriors
            .last()
            .cloned()
            .unwrap_or_else(|| self.nets.world_model.rssm.initial(1));
        let zeros = vec![0.0; self.nets.shape.action_dim];
        let action = self.row(previous_action.unwrap_or(&zeros));
        let embed = self.nets.world_model.embed(self.row(obs));
        let first = self.row(&[f32::from(u8::from(start))]);
        let (post, _) = self.nets.world_model.rssm.obs_step(&state, action, embed, &first);
        let post = self.at_mode(post);
        self.posteriors.push(post);
        self.observations.push(obs.to_vec());
    }

    /// A new episode starting with `obs` (o_0).
    pub fn reset(&mut self, obs: &[f32]) {
        self.posteriors.clear();
        self.observations.clear();
        self.actions.clear();
        self.error_sums.clear();
        self.observe(None, obs);
    }

    /// One step: the action executed at the newest step and the
    /// observation that followed.
    pub fn record(&mut self, action: &[f32], obs: &[f32]) {
        self.actions.push(action.to_vec());
        self.observe(Some(action), obs);
    }

    /// The newest time recorded.
    pub fn present(&self) -> usize {
        self.observations.len().saturating_sub(1)
    }

    /// The actor's action at the newest of `states` (imagined, with the
    /// `actions` between them), for an agent whose observations are
    /// `delay` steps late: the prior rolled through pending actions is the
    /// imagined trajectory itself.
    fn actor_action(&self, states: &[LatentState], actions: &[Vec<f32>], delay: usize) -> Vec<f32> {
        let j = states.len() - 1;
        let pending = delay.min(j);
        let PendingUse { roll, read } = self.nets.strategy.pending_use(pending, self.nets.shape.max_delay);
        let at = j - pending + roll;
        let read: Vec<f32> = actions[at..at + read].iter().flatten().copied().collect();
        let input = self
            .nets
            .shape
            .actor_input()
            .build_rows(states[at].features(), &[&read]);
        self.nets
            .actor
            .forward(input)
            .mean
            .into_data()
            .try_to_vec::<f32>()
            .expect("actions are f32")
    }

    /// Imagines `length` steps from the posterior at `anchor` (which must
    /// have been recorded), acting for an agent whose observations are
    /// `delay` steps late beyond the executed actions, and compares with
    /// what has happened up to now. Adds its errors to the episode's
    /// error-against-horizon curve when `tally` is set.
    pub fn imagine(&mut self, anchor: usize, length: usize, delay: usize, tally: bool) -> LatentTrace {
        let present = self.present();
        let anchor = anchor.min(present);
        let executed = (present - anchor).min(length);
        let mut states = vec![self.posteriors[anchor].clone()];
        let mut actions: Vec<Vec<f32>> = Vec::with_capacity(length);
        for k in 0..length {
            let action = if k < executed {
                self.actions[anchor + k].clone()
            } else {
                self.actor_action(&states, &actions, delay)
            };
            let next = self.nets.world_model.rssm.img_step(&states[k], self.row(&action));
            states.push(self.at_mode(next));
            actions.push(action);
        }
        let mut trace = LatentTrace {
            anchor,
            present,
            executed,
            ..LatentTrace::default()
        };
        if length == 0 {
            return trace;
        }
        let features = Tensor::cat(states[1..].iter().map(LatentState::features).collect(), 0);
        let decoded = self
            .nets
            .world_model
            .decode(features)
            .into_data()
            .try_to_vec::<f32>()
            .expect("observations are f32");
        for (k, state) in states[1..].iter().enumerate() {
            let time = anchor + k + 1;
            let imagined = decoded[k * self.nets.shape.input_dim()..(k + 1) * self.nets.shape.input_dim()].to_vec();
            let truth = self.observations.get(time).cloned();
            let obs_error = truth.as_ref().map(|t| rms(&imagined, t));
            let latent_error = self.posteriors.get(time).map(|post| {
                let a = state.deter.clone().into_data().try_to_vec::<f32>().expect("f32");
                let b = post.deter.clone().into_data().try_to_vec::<f32>().expect("f32");
                rms(&a, &b)
            });
            if tally && let Some(e) = obs_error {
                if self.error_sums.len() <= k {
                    self.error_sums.resize(k + 1, (0.0, 0));
                }
                self.error_sums[k].0 += f64::from(e);
                self.error_sums[k].1 += 1;
            }
            trace.imagined.push(imagined);
            trace.truth.push(truth);
            trace.obs_error.push(obs_error);
            trace.latent_error.push(latent_error);
        }
        trace
    }

    /// The mean observation error of this episode's tallied imaginations,
    /// per imagination step (index k-1 for k steps ahead).
    pub fn error_by_horizon(&self) -> Vec<f64> {
        self.error_sums
            .iter()
            .map(|&(sum, n)| if n == 0 { f64::NAN } else { sum / n as f64 })
            .collect()
    }
}

fn rms(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().max(1) as f32;
    (a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>() / n).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;

    fn probe(strategy: Strategy) -> LatentProbe {
        let device = Device::flex();
        let shape = Shape {
            obs_dim: 3,
            frame: None,
            action_dim: 2,
            strategy,
            max_delay: 2,
        };
        let nets = AgentNets::new(&ModelConfig::for_tests(), shape, 0, &device);
        LatentProbe::new(&nets, shape, strategy, &device)
    }

    fn obs(t: usize) -> Vec<f32> {
        vec![0.1 * t as f32, -0.2, 0.3]
    }

    #[test]
    fn an_imagination_over_executed_actions_meets_the_truth_where_it_has_come() {
        for strategy in Strategy::WORLD_MODEL {
            let mut p = probe(strategy);
            p.reset(&obs(0));
            for t in 1..=5 {
                p.record(&[0.5, -0.5], &obs(t));
            }
            // From o_2 with 3 executed actions and 4 imagined on.
            let trace = p.imagine(2, 7, 3, true);
            assert_eq!((trace.anchor, trace.present, trace.executed), (2, 5, 3));
            assert_eq!(trace.imagined.len(), 7);
            assert!(
                trace
                    .imagined
                    .iter()
                    .all(|o| o.len() == 3 && o.iter().all(|v| v.is_finite()))
            );
            let known: Vec<bool> = trace.truth.iter().map(Option::is_some).collect();
            assert_eq!(known, [true, true, true, false, false, false, false]);
            assert_eq!(trace.truth[0].as_deref(), Some(&obs(3)[..]));
            assert!(trace.obs_error[..3].iter().all(|e| e.is_some_and(f32::is_finite)));
            assert!(trace.latent_error[3..].iter().all(Option::is_none));
            assert_eq!(p.error_by_horizon().len(), 3);
        }
    }

    #[test]
    fn imagination_is_a_point_prediction() {
        let mut p = probe(Strategy::Extended);
        p.reset(&obs(0));
        p.record(&[0.1, 0.2], &obs(1));
        let a = p.imagine(0, 6, 2, false);
        let b = p.imagine(0, 6, 2, false);
        assert_eq!(a, b);
        // An anchor past the present is clamped to it.
        assert_eq!(p.imagine(9, 3, 2, false).anchor, 1);
    }

    #[test]
    fn the_posterior_of_the_first_step_has_no_error() {
        let mut p = probe(Strategy::Latent);
        p.reset(&obs(0));
        p.record(&[0.0, 0.0], &obs(1));
        let trace = p.imagine(0, 1, 0, false);
        // The prior at step 1 has the posterior's deterministic state.
        assert_eq!(trace.latent_error, vec![Some(0.0)]);
    }
}
