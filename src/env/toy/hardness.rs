//! The paper's three-state MDP ("Hardness of delayed control"): delay can
//! make the optimal value arbitrarily worse.
//!
//! States s1, s2, s3 (absorbing); actions a1, a2; 0 <= delta <= 1/2.
//! In s1, a1 pays 1 and stays with probability 1 - delta (else moves to
//! s2); a2 leads to s3. In s2, a2 returns to s1 with probability 1 - delta
//! (else stays); a1 leads to s3. Nothing pays in s2 or s3; reaching s3 ends
//! the episode, since nothing can be earned there.

use rand::RngExt;

use crate::env::{ActionSpace, Env, EnvSpec, FieldKind, ObsField, Task, TaskEnv, TaskRng};

/// Number of states and of actions.
const STATES: usize = 3;
const ACTIONS: usize = 2;
const ABSORBING: usize = 2;

pub struct HardnessMdp {
    spec: EnvSpec,
    delta: f64,
    state: usize,
}

impl HardnessMdp {
    pub const NAME: &'static str = "toy/hardness-mdp";
    pub const DEFAULT_DELTA: f64 = 0.25;

    /// `delta` must lie in [0, 1/2] (checked by the registry).
    pub fn new(delta: f64) -> Self {
        Self {
            spec: EnvSpec {
                name: Self::NAME.to_string(),
                obs_fields: vec![ObsField::new("state (one-hot)", STATES, FieldKind::Position)],
                action: ActionSpace::Discrete { n: ACTIONS },
                dt: 1.0,
                episode_limit: 200,
                frame: None,
            },
            delta,
            state: 0,
        }
    }

    pub fn delta(&self) -> f64 {
        self.delta
    }

    /// The current state: 0, 1, 2 for s1, s2, s3.
    pub fn state(&self) -> usize {
        self.state
    }

    /// Transition probabilities P(s' | s, a).
    pub fn transition(&self, state: usize, action: usize) -> [f64; STATES] {
        let d = self.delta;
        match (state, action) {
            (0, 0) => [1.0 - d, d, 0.0],
            (1, 1) => [1.0 - d, d, 0.0],
            _ => [0.0, 0.0, 1.0],
        }
    }

    pub fn reward(state: usize, action: usize) -> f64 {
        if state == 0 && action == 0 { 1.0 } else { 0.0 }
    }
}

/// The index of the largest score: how a discrete action vector is read.
pub(crate) fn argmax(scores: &[f64]) -> usize {
    let mut best = 0;
    for (i, &s) in scores.iter().enumerate() {
        if s > scores[best] {
            best = i;
        }
    }
    best
}

impl Task for HardnessMdp {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, _rng: &mut TaskRng) {
        self.state = 0;
    }

    fn step(&mut self, action: &[f64], rng: &mut TaskRng) -> (f64, bool) {
        let a = argmax(action);
        let reward = Self::reward(self.state, a);
        let p = self.transition(self.state, a);
        let u: f64 = rng.random();
        self.state = if u < p[0] {
            0
        } else if u < p[0] + p[1] {
            1
        } else {
            ABSORBING
        };
        (reward, self.state == ABSORBING)
    }

    fn observe(&self, obs: &mut [f64]) {
        obs.fill(0.0);
        obs[self.state] = 1.0;
    }
}

/// Optimal values of the MDP, undelayed and under a constant observation
/// delay, by value iteration over the extended state (last observed state,
/// pending actions), and the paper's closed forms for d = 1.
pub struct HardnessValues;

impl HardnessValues {
    /// The paper's V*(s1) = (1 - gamma delta) / (1 - gamma).
    pub fn closed_form_undelayed(gamma: f64, delta: f64) -> f64 {
        (1.0 - gamma * delta) / (1.0 - gamma)
    }

    /// The paper's delayed (d = 1) value 1 / (1 - gamma (1 - delta)).
    pub fn closed_form_delayed(gamma: f64, delta: f64) -> f64 {
        1.0 / (1.0 - gamma * (1.0 - delta))
    }

    /// The paper's ratio (1 - gamma) / ((1 - gamma delta)(1 - gamma (1 - delta))).
    pub fn closed_form_ratio(gamma: f64, delta: f64) -> f64 {
        (1.0 - gamma) / ((1.0 - gamma * delta) * (1.0 - gamma * (1.0 - delta)))
    }

    /// The optimal value from s1 when observations arrive `delay` steps
    /// late (0 = undelayed), solved over the extended states. At the start
    /// the agent knows s1 and acts on it; until the first new observation
    /// arrives it acts on s1 and the actions taken since, as the delayed
    /// environment hands them over.
    pub fn solve(gamma: f64, delta: f64, delay: usize) -> f64 {
        let mdp = HardnessMdp::new(delta);
        // Extended state: (observed state, pending actions of length k <= d),
        // pending encoded in base ACTIONS with its length.
        let mut index = std::collections::HashMap::new();
        let mut states = Vec::new();
        for k in 0..=delay {
            for s in 0..STATES {
                for code in 0..ACTIONS.pow(k as u32) {
                    let pending: Vec<usize> = (0..k)
                        .map(|i| code / ACTIONS.pow((k - 1 - i) as u32) % ACTIONS)
                        .collect();
                    index.insert((s, pending.clone()), states.len());
                    states.push((s, pending));
                }
            }
        }
        // Belief over the current state after applying the pending actions.
        let belief = |s: usize, pending: &[usize]| {
            let mut b = [0.0; STATES];
            b[s] = 1.0;
            for &a in pending {
                let mut next = [0.0; STATES];
                for (from, &p) in b.iter().enumerate() {
                    for (to, q) in mdp.transition(from, a).iter().enumerate() {
                        next[to] += p * q;
                    }
                }
                b = next;
            }
            b
        };
        let mut values = vec![0.0; states.len()];
        for _ in 0..100_000 {
            let mut change: f64 = 0.0;
            for (i, (s, pending)) in states.iter().enumerate() {
                if *s == ABSORBING {
                    continue;
                }
                let b = belief(*s, pending);
                let best = (0..ACTIONS)
                    .map(|a| {
                        let reward: f64 = (0..STATES).map(|c| b[c] * HardnessMdp::reward(c, a)).sum();
                        let future = if pending.len() < delay {
                            let mut next = pending.clone();
                            next.push(a);
                            values[index[&(*s, next)]]
                        } else if delay == 0 {
                            mdp.transition(*s, a)
                                .iter()
                                .enumerate()
                                .map(|(to, p)| p * values[index[&(to, vec![])]])
                                .sum()
                        } else {
                            let mut next: Vec<usize> = pending[1..].to_vec();
                            next.push(a);
                            mdp.transition(*s, pending[0])
                                .iter()
                                .enumerate()
                                .map(|(to, p)| p * values[index[&(to, next.clone())]])
                                .sum()
                        };
                        reward + gamma * future
                    })
                    .fold(f64::NEG_INFINITY, f64::max);
                change = change.max((best - values[i]).abs());
                values[i] = best;
            }
            if change < 1e-12 {
                break;
            }
        }
        values[index[&(0, vec![])]]
    }
}

/// The longest delay [`hardness_report`] solves for: the extended state
/// space has 3 x 2^d states.
pub const MAX_HARDNESS_DELAY: usize = 8;

/// The paper's example as a class sees it: a table of V*(s1), the delayed
/// value and their ratio beside the closed forms, over a grid of gamma and
/// delta (or the values given), then a Monte Carlo check of the undelayed
/// value on the environment itself. `delaylab env hardness` and
/// `examples/hardness.rs` print it. An argument out of its range is refused
/// with the range.
pub fn hardness_report(gamma: Option<f64>, delta: Option<f64>, delay: usize) -> Result<String, String> {
    use std::fmt::Write as _;
    if gamma.is_some_and(|g| !(0.0..1.0).contains(&g)) {
        return Err("--gamma must lie in [0, 1)".into());
    }
    if delta.is_some_and(|d| !(0.0..=0.5).contains(&d)) {
        return Err("--delta must lie in [0, 0.5]".into());
    }
    if delay > MAX_HARDNESS_DELAY {
        return Err(format!(
            "--delay {delay}: the extended state space has 3 x 2^d states; keep d <= {MAX_HARDNESS_DELAY}"
        ));
    }
    let gammas = gamma.map_or(vec![0.9, 0.95, 0.99], |g| vec![g]);
    let deltas = delta.map_or(vec![0.0, 0.1, 0.25, 0.4, 0.5], |d| vec![d]);
    let d = delay;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Three-state MDP: reward 1 for a1 in s1; a wrong action leads to absorbing s3."
    );
    let _ = writeln!(
        out,
        "V*: optimal value from s1 without delay; V~*: with observations {d} step(s) late,"
    );
    let _ = writeln!(
        out,
        "both by value iteration over the (observed state, pending actions) extended state.\n"
    );
    let _ = writeln!(
        out,
        "{:>6} {:>6} {:>10} {:>10} {:>8} {:>14} {:>14}",
        "gamma", "delta", "V*(s1)", "V~*(s1)", "ratio", "ratio d=1 paper", "V~* d=1 paper"
    );
    for &gamma in &gammas {
        for &delta in &deltas {
            let v = HardnessValues::solve(gamma, delta, 0);
            let vd = HardnessValues::solve(gamma, delta, d);
            let _ = writeln!(
                out,
                "{gamma:>6.3} {delta:>6.2} {v:>10.3} {vd:>10.3} {:>8.4} {:>14.4} {:>14.3}",
                vd / v,
                HardnessValues::closed_form_ratio(gamma, delta),
                HardnessValues::closed_form_delayed(gamma, delta),
            );
        }
    }
    let _ = writeln!(
        out,
        "\nThe paper: ratio = (1 - gamma) / ((1 - gamma delta)(1 - gamma (1 - delta))), smallest at"
    );
    let _ = writeln!(
        out,
        "delta = 1/2, where it goes to 0 as gamma goes to 1. For any delay >= 1 the delayed value is"
    );
    let _ = writeln!(
        out,
        "the same here: once the agent cannot see the current state it can only keep playing a1.\n"
    );
    // Monte Carlo: the undelayed optimal policy (a1 in s1, a2 in s2) on the
    // environment, discounted returns averaged over episodes.
    let gamma = gammas[gammas.len() - 1];
    let delta = delta.unwrap_or(0.3);
    let mut env = TaskEnv::new(HardnessMdp::new(delta));
    env.reset(Some(1));
    let episodes = 4000;
    let mut total = 0.0;
    for _ in 0..episodes {
        env.reset(None);
        let mut discount = 1.0;
        loop {
            let in_s1 = env.observation()[0] == 1.0;
            let action = if in_s1 { [1.0, 0.0] } else { [0.0, 1.0] };
            let step = env.step(&action).map_err(|e| e.to_string())?;
            total += discount * step.reward;
            discount *= gamma;
            if step.is_last() {
                break;
            }
        }
    }
    let limit = env.spec().episode_limit as i32;
    let _ = writeln!(
        out,
        "Monte Carlo, gamma = {gamma}, delta = {delta}: the undelayed optimal policy earns {:.3} over {episodes} episodes of {limit} steps",
        total / episodes as f64,
    );
    let _ = writeln!(
        out,
        "(V* = {:.3} for an endless episode; about V* (1 - gamma^{limit}) = {:.3} within the limit).",
        HardnessValues::closed_form_undelayed(gamma, delta),
        HardnessValues::closed_form_undelayed(gamma, delta) * (1.0 - gamma.powi(limit)),
    );
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_tables_the_values_and_refuses_bad_arguments() {
        let text = hardness_report(Some(0.9), Some(0.3), 1).unwrap();
        let ratio = HardnessValues::closed_form_ratio(0.9, 0.3);
        assert!(text.contains(&format!("{ratio:.4}")), "{text}");
        assert!(text.contains("Monte Carlo, gamma = 0.9, delta = 0.3"), "{text}");
        assert!(hardness_report(Some(1.0), None, 1).unwrap_err().contains("--gamma"));
        assert!(hardness_report(None, Some(0.7), 1).unwrap_err().contains("--delta"));
        assert!(hardness_report(None, None, 9).unwrap_err().contains("d <= 8"));
    }

    #[test]
    fn value_iteration_reproduces_the_closed_forms() {
        for gamma in [0.5, 0.9, 0.99] {
            for delta in [0.0, 0.1, 0.25, 0.4, 0.5] {
                let undelayed = HardnessValues::solve(gamma, delta, 0);
                let delayed = HardnessValues::solve(gamma, delta, 1);
                let tol = 1e-9 * undelayed.max(1.0);
                assert!((undelayed - HardnessValues::closed_form_undelayed(gamma, delta)).abs() < tol);
                assert!((delayed - HardnessValues::closed_form_delayed(gamma, delta)).abs() < tol);
                let ratio = delayed / undelayed;
                assert!((ratio - HardnessValues::closed_form_ratio(gamma, delta)).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn longer_delays_are_never_better() {
        let (gamma, delta) = (0.95, 0.3);
        let values: Vec<f64> = (0..4).map(|d| HardnessValues::solve(gamma, delta, d)).collect();
        for pair in values.windows(2) {
            assert!(pair[1] <= pair[0] + 1e-12, "{values:?}");
        }
        // Without stochasticity delay costs nothing.
        assert!((HardnessValues::solve(gamma, 0.0, 3) - HardnessValues::solve(gamma, 0.0, 0)).abs() < 1e-9);
    }

    #[test]
    fn the_wrong_action_ends_in_the_absorbing_state() {
        let mut env = TaskEnv::new(HardnessMdp::new(0.25));
        env.reset(Some(0));
        assert_eq!(env.observation(), &[1.0, 0.0, 0.0]);
        let step = env.step(&[0.0, 1.0]).unwrap();
        assert_eq!((step.reward, step.terminated), (0.0, true));
        assert_eq!(env.observation(), &[0.0, 0.0, 1.0]);
    }

    #[test]
    fn staying_in_s1_pays_one_and_follows_delta() {
        let mut env = TaskEnv::new(HardnessMdp::new(0.25));
        env.reset(Some(5));
        let (mut moved, n) = (0, 20_000);
        for _ in 0..n {
            env.reset(None);
            let step = env.step(&[1.0, 0.0]).unwrap();
            assert_eq!(step.reward, 1.0);
            moved += usize::from(env.observation()[1] == 1.0);
        }
        let rate = moved as f64 / n as f64;
        // Binomial standard error at n = 20000 is 0.003; 5 sigma.
        assert!((rate - 0.25).abs() < 0.016, "{rate}");
    }
}
