//! The task registry: stable task names (scenario files use them) to
//! environments.

use super::dmc::{DmcTask, DmcTaskKind};
use super::gym::{GymTask, GymTaskKind};
use super::toy::{HardnessMdp, Pendulum};
use super::{Env, EnvError, TaskEnv};

/// Named numeric task parameters, such as the hardness MDP's `delta`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TaskParams(pub Vec<(String, f64)>);

impl TaskParams {
    /// Takes the parameter `name` out, if given.
    fn take(&mut self, name: &str) -> Option<f64> {
        let at = self.0.iter().position(|(n, _)| n == name)?;
        Some(self.0.remove(at).1)
    }

    /// Fails on the first parameter the task does not know.
    fn finish(self, task: &str, valid: &[&'static str]) -> Result<(), EnvError> {
        match self.0.into_iter().next() {
            Some((param, _)) => Err(EnvError::UnknownParam {
                task: task.to_string(),
                param,
                valid: valid.to_vec(),
            }),
            None => Ok(()),
        }
    }
}

/// Every task name, in the order `delaylab env list` shows them.
pub fn task_names() -> Vec<&'static str> {
    GymTaskKind::ALL
        .iter()
        .map(|k| k.name())
        .chain(DmcTaskKind::ALL.iter().map(|k| k.name()))
        .chain([Pendulum::NAME, HardnessMdp::NAME])
        .collect()
}

/// Makes the task `name` with its default parameters.
pub fn make(name: &str) -> Result<Box<dyn Env>, EnvError> {
    make_with(name, TaskParams::default())
}

/// Makes the task `name`; `params` must all be known to the task.
pub fn make_with(name: &str, mut params: TaskParams) -> Result<Box<dyn Env>, EnvError> {
    if let Some(kind) = GymTaskKind::ALL.into_iter().find(|k| k.name() == name) {
        params.finish(name, &[])?;
        return Ok(Box::new(TaskEnv::new(GymTask::new(kind)?)));
    }
    if let Some(kind) = DmcTaskKind::ALL.into_iter().find(|k| k.name() == name) {
        params.finish(name, &[])?;
        return Ok(Box::new(TaskEnv::new(DmcTask::new(kind)?)));
    }
    match name {
        Pendulum::NAME => {
            params.finish(name, &[])?;
            Ok(Box::new(TaskEnv::new(Pendulum::new())))
        }
        HardnessMdp::NAME => {
            let delta = params.take("delta").unwrap_or(HardnessMdp::DEFAULT_DELTA);
            params.finish(name, &["delta"])?;
            if !(0.0..=0.5).contains(&delta) {
                return Err(EnvError::ParamOutOfRange {
                    param: "delta",
                    value: delta,
                    expected: "0 <= delta <= 0.5",
                });
            }
            Ok(Box::new(TaskEnv::new(HardnessMdp::new(delta))))
        }
        _ => Err(EnvError::UnknownTask {
            name: name.to_string(),
            known: task_names().into_iter().map(String::from).collect(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_task_lists_the_known_ones() {
        let err = make("gym/HalfCheetah-v5").err().unwrap().to_string();
        assert!(err.contains("unknown task `gym/HalfCheetah-v5`"), "{err}");
        assert!(err.contains("did you mean `gym/HalfCheetah-v4`?"), "{err}");
        for name in task_names() {
            assert!(err.contains(name), "{err} lacks {name}");
        }
    }

    #[test]
    fn parameters_are_checked() {
        let err = make_with("toy/pendulum", TaskParams(vec![("delta".into(), 0.1)]))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("has no parameter `delta` (it takes none)"), "{err}");
        let err = make_with("toy/hardness-mdp", TaskParams(vec![("delta".into(), 0.7)]))
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("0 <= delta <= 0.5"), "{err}");
        let env = make_with("toy/hardness-mdp", TaskParams(vec![("delta".into(), 0.5)])).unwrap();
        assert_eq!(env.spec().obs_dim(), 3);
    }
}
