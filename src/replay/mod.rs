//! The replay buffer: undelayed transitions from every environment, sampled
//! as uniform fixed-length sequences for world-model training.
//!
//! # Storage
//!
//! Each parallel environment writes its own *stream*, so that a sampled
//! sequence is always consecutive steps of one environment, whatever order
//! the environments' transitions are inserted in. The capacity (in steps)
//! is split evenly over the streams when the replay is made: stream `i`
//! keeps `capacity / streams` steps, plus one for the first
//! `capacity % streams` streams, so the total is exactly `capacity`. A
//! full stream overwrites its oldest step.
//!
//! A step is stored as it comes from [`DelayedEnv::drain_transitions`]: in
//! undelayed alignment (o_k with r_k and a_k), with the actions executed
//! from o_k until it arrived (`action_next`, `max_delay * action_dim`
//! values, zero padded) and its delay, for the delay strategies. Every
//! field lives in one flat ring allocated when the replay is made (values
//! as `f32`, the three flags packed in one byte), so an insert copies and
//! allocates nothing.
//!
//! Which sequences may be drawn is in `sample.rs`; saving and loading, with
//! the file format, in `file.rs`.
//!
//! [`DelayedEnv::drain_transitions`]: crate::delay::DelayedEnv::drain_transitions

mod config;
mod file;
mod sample;
#[cfg(test)]
mod tests;

pub use config::{ConfigMismatch, ReplayConfig};
pub use sample::Batch;

use std::io;
use std::path::PathBuf;

use rand::SeedableRng;

use crate::delay::Transition;
use crate::env::TaskRng;
use config::describe_mismatches;

/// Everything that can go wrong with a replay buffer.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("invalid replay configuration: {0}")]
    Config(String),
    #[error("stream {stream} does not exist: the replay has {streams} streams")]
    NoStream { stream: usize, streams: usize },
    #[error("transition field `{field}` has {got} values, the replay stores {expected}")]
    Shape {
        field: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("transition delay {delay} exceeds the replay's maximum delay {max_delay}")]
    Delay { delay: usize, max_delay: usize },
    #[error(
        "stream {stream}: a transition at time {time} that is not first does not continue the newest stored step \
         (time {previous}{})",
        if *ended { ", which ended its episode" } else { "" }
    )]
    Discontinuity {
        stream: usize,
        previous: u64,
        ended: bool,
        time: usize,
    },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{}: not a delaylab replay file (wrong magic bytes)", path.display())]
    Magic { path: PathBuf },
    #[error("{}: replay file format version {found}, this build reads versions 1 to {supported}", path.display())]
    Version { path: PathBuf, found: u32, supported: u32 },
    #[error("{}: the replay file is truncated: it ends inside {what}", path.display())]
    Truncated { path: PathBuf, what: String },
    #[error("{}: the replay file is corrupt: {message}", path.display())]
    Corrupt { path: PathBuf, message: String },
    #[error("{}: the saved replay does not fit this run: {}", path.display(), describe_mismatches(mismatches))]
    Mismatch {
        path: PathBuf,
        mismatches: Vec<ConfigMismatch>,
    },
}

const FIRST: u8 = 1;
const LAST: u8 = 2;
const TERMINAL: u8 = 4;

/// Keeps the replay's generator apart from generators seeded with the
/// same number elsewhere (the environments').
const SAMPLE_STREAM: u64 = 0x5265_706c_6179_2d31;

/// One environment's ring of steps.
#[derive(Clone, Debug)]
struct Stream {
    capacity: usize,
    /// Steps kept.
    len: usize,
    /// Where the next step is written.
    write: usize,
    /// Steps ever inserted.
    inserted: u64,
    time: Vec<u64>,
    obs: Vec<f32>,
    frames: Vec<u8>,
    action: Vec<f32>,
    reward: Vec<f32>,
    flags: Vec<u8>,
    action_next: Vec<f32>,
    delay: Vec<u32>,
}

impl Stream {
    fn new(capacity: usize, config: &ReplayConfig) -> Self {
        Self {
            capacity,
            len: 0,
            write: 0,
            inserted: 0,
            time: vec![0; capacity],
            obs: vec![0.0; capacity * config.obs_dim],
            frames: vec![0; capacity * config.frame_len],
            action: vec![0.0; capacity * config.action_dim],
            reward: vec![0.0; capacity],
            flags: vec![0; capacity],
            action_next: vec![0.0; capacity * config.action_next_dim()],
            delay: vec![0; capacity],
        }
    }

    /// Valid starts of a sequence of `seq_len` steps.
    fn starts(&self, seq_len: usize) -> u64 {
        (self.len + 1).saturating_sub(seq_len) as u64
    }

    /// Ring index of the oldest kept step.
    fn oldest(&self) -> usize {
        (self.write + self.capacity - self.len) % self.capacity
    }

    /// The ring ranges (start, count) holding `count` steps from the kept
    /// step `from` on (0 = oldest), in order: the second is empty unless
    /// they wrap around the end of the ring.
    fn segments(&self, from: usize, count: usize) -> [(usize, usize); 2] {
        let start = (self.oldest() + from) % self.capacity;
        let first = count.min(self.capacity - start);
        [(start, first), (0, count - first)]
    }

    fn newest(&self) -> Option<usize> {
        (self.len > 0).then(|| (self.write + self.capacity - 1) % self.capacity)
    }
}

/// Counts for progress displays.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplayStats {
    /// Steps kept now.
    pub len: usize,
    pub capacity: usize,
    /// Steps ever inserted.
    pub steps_inserted: u64,
    /// Episodes ever started (steps inserted with `is_first`).
    pub episodes: u64,
    /// Sequences ever sampled.
    pub sequences_sampled: u64,
}

/// The replay buffer. See the [module documentation](self).
#[derive(Clone, Debug)]
pub struct Replay {
    config: ReplayConfig,
    streams: Vec<Stream>,
    rng: TaskRng,
    episodes: u64,
    sequences_sampled: u64,
}

impl Replay {
    /// An empty replay; all its storage is allocated here. `seed` seeds
    /// the sampling.
    pub fn new(config: ReplayConfig, seed: u64) -> Result<Self, ReplayError> {
        config.validate().map_err(ReplayError::Config)?;
        Ok(Self {
            streams: (0..config.streams)
                .map(|i| Stream::new(config.stream_capacity(i), &config))
                .collect(),
            config,
            rng: TaskRng::seed_from_u64(seed ^ SAMPLE_STREAM),
            episodes: 0,
            sequences_sampled: 0,
        })
    }

    pub fn config(&self) -> &ReplayConfig {
        &self.config
    }

    /// Steps kept now, over all streams.
    pub fn len(&self) -> usize {
        self.streams.iter().map(|s| s.len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Steps kept at most, over all streams.
    pub fn capacity(&self) -> usize {
        self.config.capacity
    }

    /// Steps ever inserted, over all streams (overwritten ones included).
    pub fn steps_inserted(&self) -> u64 {
        self.streams.iter().map(|s| s.inserted).sum()
    }

    /// Steps kept now in one stream.
    pub fn stream_len(&self, stream: usize) -> usize {
        self.streams[stream].len
    }

    pub fn stats(&self) -> ReplayStats {
        ReplayStats {
            len: self.len(),
            capacity: self.capacity(),
            steps_inserted: self.steps_inserted(),
            episodes: self.episodes,
            sequences_sampled: self.sequences_sampled,
        }
    }

    /// Valid starts of a sequence of `seq_len` steps, over all streams.
    pub fn valid_starts(&self, seq_len: usize) -> u64 {
        self.streams.iter().map(|s| s.starts(seq_len)).sum()
    }

    /// Whether some stream holds `seq_len` steps.
    pub fn can_sample(&self, seq_len: usize) -> bool {
        self.valid_starts(seq_len) > 0
    }

    /// Stores one step of environment `stream`, overwriting that stream's
    /// oldest step when it is full. Within a stream a step that is not
    /// `is_first` must continue the newest stored one (the next time, in
    /// an episode that has not ended).
    pub fn insert(&mut self, stream: usize, transition: &Transition<'_>) -> Result<(), ReplayError> {
        let config = &self.config;
        let shapes = [
            ("obs", config.obs_dim, transition.obs.len()),
            ("frame", config.frame_len, transition.frame.len()),
            ("action", config.action_dim, transition.action.len()),
            ("action_next", config.action_next_dim(), transition.action_next.len()),
        ];
        for (field, expected, got) in shapes {
            if got != expected {
                return Err(ReplayError::Shape { field, expected, got });
            }
        }
        if transition.delay > config.max_delay {
            return Err(ReplayError::Delay {
                delay: transition.delay,
                max_delay: config.max_delay,
            });
        }
        let streams = self.streams.len();
        let s = self
            .streams
            .get_mut(stream)
            .ok_or(ReplayError::NoStream { stream, streams })?;
        if let Some(newest) = s.newest().filter(|_| !transition.is_first) {
            let previous = s.time[newest];
            let ended = s.flags[newest] & LAST != 0;
            if ended || transition.time as u64 != previous + 1 {
                return Err(ReplayError::Discontinuity {
                    stream,
                    previous,
                    ended,
                    time: transition.time,
                });
            }
        }

        let at = s.write;
        let (obs_dim, action_dim, next_dim) = (config.obs_dim, config.action_dim, config.action_next_dim());
        s.time[at] = transition.time as u64;
        narrow(&mut s.obs[at * obs_dim..(at + 1) * obs_dim], transition.obs);
        let frame_len = config.frame_len;
        s.frames[at * frame_len..(at + 1) * frame_len].copy_from_slice(transition.frame);
        narrow(&mut s.action[at * action_dim..(at + 1) * action_dim], transition.action);
        s.reward[at] = transition.reward as f32;
        s.flags[at] = (u8::from(transition.is_first) * FIRST)
            | (u8::from(transition.is_last) * LAST)
            | (u8::from(transition.is_terminal) * TERMINAL);
        narrow(
            &mut s.action_next[at * next_dim..(at + 1) * next_dim],
            transition.action_next,
        );
        s.delay[at] = transition.delay as u32;

        s.write = (at + 1) % s.capacity;
        s.len = (s.len + 1).min(s.capacity);
        s.inserted += 1;
        self.episodes += u64::from(transition.is_first);
        Ok(())
    }
}

/// Copies f64 values into f32 storage (representable values exactly).
fn narrow(dst: &mut [f32], src: &[f64]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = s as f32;
    }
}
