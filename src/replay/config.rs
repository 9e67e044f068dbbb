//! The sizes of a replay buffer, and how two of them differ.

use std::fmt;

/// The sizes of a replay buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReplayConfig {
    /// Steps kept, over all streams together (the paper: 1e6).
    pub capacity: usize,
    pub obs_dim: usize,
    pub action_dim: usize,
    /// Actions in each step's `action_next`.
    pub max_delay: usize,
    /// Parallel environments, one stream each.
    pub streams: usize,
    /// Bytes of each step's camera picture (pixel observations; else 0).
    /// Frames are kept as the bytes they are, not as numbers.
    pub frame_len: usize,
}

impl ReplayConfig {
    /// Steps that stream `stream` keeps.
    pub fn stream_capacity(&self, stream: usize) -> usize {
        self.capacity / self.streams + usize::from(stream < self.capacity % self.streams)
    }

    /// Values of `action_next` per step: `max_delay * action_dim`.
    pub fn action_next_dim(&self) -> usize {
        self.max_delay * self.action_dim
    }

    /// Bytes one stored step takes (in memory and in a saved file).
    pub fn bytes_per_step(&self) -> usize {
        // time (8), reward (4), flags (1), delay (4), and the f32 vectors.
        17 + self.frame_len + 4 * (self.obs_dim + self.action_dim + self.action_next_dim())
    }

    /// The fields in which `self` differs from `expected`.
    pub fn mismatches(&self, expected: &ReplayConfig) -> Vec<ConfigMismatch> {
        let fields = [
            ("capacity", self.capacity, expected.capacity),
            ("obs_dim", self.obs_dim, expected.obs_dim),
            ("action_dim", self.action_dim, expected.action_dim),
            ("max_delay", self.max_delay, expected.max_delay),
            ("streams", self.streams, expected.streams),
            ("frame_len", self.frame_len, expected.frame_len),
        ];
        fields
            .into_iter()
            .filter(|(_, found, expected)| found != expected)
            .map(|(field, found, expected)| ConfigMismatch { field, expected, found })
            .collect()
    }

    pub(super) fn validate(&self) -> Result<(), String> {
        if self.streams == 0 {
            return Err("a replay needs at least one stream".into());
        }
        if self.capacity < self.streams {
            return Err(format!(
                "capacity {} is less than one step for each of the {} streams",
                self.capacity, self.streams
            ));
        }
        if u32::try_from(self.max_delay).is_err() {
            return Err(format!("max_delay {} is too large", self.max_delay));
        }
        let bytes = self
            .max_delay
            .checked_mul(self.action_dim)
            .and_then(|next| next.checked_add(self.obs_dim)?.checked_add(self.action_dim))
            .and_then(|per_step| per_step.checked_mul(4)?.checked_add(self.frame_len))
            .and_then(|per_step| per_step.checked_mul(self.capacity));
        match bytes {
            Some(bytes) if bytes <= isize::MAX as usize => Ok(()),
            _ => Err(format!(
                "capacity {} of steps with obs_dim {}, action_dim {} and max_delay {} does not fit in memory",
                self.capacity, self.obs_dim, self.action_dim, self.max_delay
            )),
        }
    }
}

/// One field in which a saved replay differs from the run loading it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConfigMismatch {
    pub field: &'static str,
    /// What the run expects.
    pub expected: usize,
    /// What the file holds.
    pub found: usize,
}

impl fmt::Display for ConfigMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} is {} in the file, {} expected",
            self.field, self.found, self.expected
        )
    }
}

pub(super) fn describe_mismatches(mismatches: &[ConfigMismatch]) -> String {
    let parts: Vec<String> = mismatches.iter().map(ToString::to_string).collect();
    parts.join("; ")
}
