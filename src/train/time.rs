//! Where a training session's wall time goes: acting, updates,
//! evaluation, checkpoints. `delaylab train` prints it when a session
//! ends, which says at once whether a run is bound by its updates.

/// Where a session's wall time went (this session only, not the run's
/// earlier ones), in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TimeSplit {
    /// Acting in the training environments and stepping them (the
    /// prefill's random actions included).
    pub acting: f64,
    /// The learner's updates.
    pub updating: f64,
    /// Evaluation episodes.
    pub evaluating: f64,
    /// Writing checkpoints.
    pub saving: f64,
}

impl TimeSplit {
    pub fn total(&self) -> f64 {
        self.acting + self.updating + self.evaluating + self.saving
    }
}

impl std::fmt::Display for TimeSplit {
    /// "updates 71 %, acting 14 %, evaluation 12 %, checkpoints 3 %".
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let total = self.total().max(f64::MIN_POSITIVE);
        let share = |x: f64| 100.0 * x / total;
        write!(
            f,
            "updates {:.0} %, acting {:.0} %, evaluation {:.0} %, checkpoints {:.0} %",
            share(self.updating),
            share(self.acting),
            share(self.evaluating),
            share(self.saving)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::TimeSplit;

    #[test]
    fn the_time_split_prints_each_share_of_the_total() {
        let split = TimeSplit {
            acting: 1.0,
            updating: 6.0,
            evaluating: 2.5,
            saving: 0.5,
        };
        assert_eq!(
            split.to_string(),
            "updates 60 %, acting 10 %, evaluation 25 %, checkpoints 5 %"
        );
        assert_eq!(
            TimeSplit::default().to_string(),
            "updates 0 %, acting 0 %, evaluation 0 %, checkpoints 0 %"
        );
    }
}
