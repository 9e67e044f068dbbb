//! Drawing delays from a [`DelaySpec`].

use rand::RngExt;

use super::{DelaySpec, DelaySpecError};
use crate::env::TaskRng;

/// A loaded, checked delay distribution, ready to draw from.
#[derive(Clone, Debug, PartialEq)]
pub enum DelaySampler {
    Constant(usize),
    Uniform {
        min: usize,
        max: usize,
    },
    /// Values with their cumulative probabilities (the last is 1).
    Weighted {
        values: Vec<usize>,
        cumulative: Vec<f64>,
    },
}

impl DelaySampler {
    /// From a spec whose histogram, if any, has been read (see
    /// [`DelaySpec::load`]).
    pub fn new(spec: &DelaySpec) -> Result<Self, DelaySpecError> {
        spec.validate()?;
        Ok(match spec {
            DelaySpec::Constant(d) => DelaySampler::Constant(*d),
            DelaySpec::Uniform { min, max } if min == max => DelaySampler::Constant(*min),
            DelaySpec::Uniform { min, max } => DelaySampler::Uniform { min: *min, max: *max },
            DelaySpec::Weighted(pairs) => {
                let total: f64 = pairs.iter().map(|(_, w)| w).sum();
                let mut acc = 0.0;
                let (values, mut cumulative): (Vec<usize>, Vec<f64>) = pairs
                    .iter()
                    .map(|(d, w)| {
                        acc += w / total;
                        (*d, acc)
                    })
                    .unzip();
                *cumulative.last_mut().expect("validated: not empty") = 1.0;
                DelaySampler::Weighted { values, cumulative }
            }
            DelaySpec::Histogram(path) => {
                return Err(DelaySpecError::Syntax {
                    text: format!("hist:{} (read the histogram first)", path.display()),
                });
            }
        })
    }

    pub fn constant(d: usize) -> Self {
        DelaySampler::Constant(d)
    }

    /// The largest delay this can draw.
    pub fn max(&self) -> usize {
        match self {
            DelaySampler::Constant(d) => *d,
            DelaySampler::Uniform { max, .. } => *max,
            DelaySampler::Weighted { values, cumulative } => {
                let mut previous = 0.0;
                let mut max = 0;
                for (v, c) in values.iter().zip(cumulative) {
                    if *c > previous {
                        max = max.max(*v);
                    }
                    previous = *c;
                }
                max
            }
        }
    }

    pub fn sample(&self, rng: &mut TaskRng) -> usize {
        match self {
            DelaySampler::Constant(d) => *d,
            DelaySampler::Uniform { min, max } => rng.random_range(*min..=*max),
            DelaySampler::Weighted { values, cumulative } => {
                let u: f64 = rng.random();
                let at = cumulative.partition_point(|c| *c <= u).min(values.len() - 1);
                values[at]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn weighted_draws_follow_the_weights() {
        let sampler = DelaySampler::new(&DelaySpec::Weighted(vec![(2, 1.0), (5, 3.0), (9, 0.0)])).unwrap();
        assert_eq!(sampler.max(), 5, "a value of weight 0 is never drawn");
        let mut rng = TaskRng::seed_from_u64(3);
        let n = 40_000;
        let fives = (0..n).filter(|_| sampler.sample(&mut rng) == 5).count();
        // p = 0.75, standard error 0.0022 at this n; 5 sigma.
        assert!((fives as f64 / n as f64 - 0.75).abs() < 0.011);
    }

    #[test]
    fn uniform_draws_cover_the_range() {
        let sampler = DelaySampler::new(&DelaySpec::Uniform { min: 2, max: 4 }).unwrap();
        let mut rng = TaskRng::seed_from_u64(0);
        let mut seen = [0usize; 5];
        for _ in 0..3000 {
            seen[sampler.sample(&mut rng)] += 1;
        }
        assert_eq!(seen[..2], [0, 0]);
        assert!(seen[2..].iter().all(|&c| c > 850), "{seen:?}");
        assert_eq!(
            DelaySampler::new(&DelaySpec::Uniform { min: 3, max: 3 }).unwrap(),
            DelaySampler::Constant(3)
        );
    }
}
