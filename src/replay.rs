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
//! # Sampling
//!
//! A sequence of length L may start at any kept step that has L - 1 kept
//! steps after it in the same stream: in a stream holding n steps there
//! are n - L + 1 starts, from the oldest kept step to the step L - 1
//! before the newest. A sequence therefore never starts before the oldest
//! kept step, never reaches past the newest one (the write position), and
//! never mixes streams. Starts are drawn uniformly over all valid starts of
//! all streams (a stream holding more steps is sampled proportionally
//! more), with replacement, by the replay's own seeded generator: the same
//! seed and the same inserts give the same batches.
//!
//! Sequences may cross episode boundaries, as in DreamerV3: the world model
//! resets its state where `is_first` is set, which is true at o_0 of every
//! episode (o_0 is stored) and, in the batch only, on the first step of
//! every sampled sequence.
//!
//! # Checkpoints
//!
//! [`Replay::save`] writes a compact binary file (format below) and
//! [`Replay::load`] reads it back; sampling and inserting then continue
//! exactly as they would have without the pause. The file is written
//! beside its target and renamed into place, so an interrupted save leaves
//! the previous checkpoint intact.
//!
//! Format, version 2, every number little-endian (version 1, without
//! frames, is still read):
//!
//! ```text
//! magic        8 bytes  "DLREPLAY"
//! version      u32      2
//! config       6 x u64  capacity, obs_dim, action_dim, max_delay, streams,
//!                       frame_len (version 1: the first five)
//! generator    32 bytes ChaCha8 seed, u64 stream, u128 word position
//! counters     2 x u64  episodes started, sequences sampled
//! per stream   u64 len (steps kept), u64 inserted (steps ever inserted),
//!              then the kept steps, oldest first, field by field:
//!              time      u64 x len
//!              obs       f32 x len * obs_dim
//!              frames    u8  x len * frame_len (not in version 1)
//!              action    f32 x len * action_dim
//!              reward    f32 x len
//!              flags     u8  x len   (bit 0 is_first, 1 is_last, 2 is_terminal)
//!              action_next f32 x len * max_delay * action_dim
//!              delay     u32 x len
//! end          8 bytes  "DLRP-END"
//! ```
//!
//! [`DelayedEnv::drain_transitions`]: crate::delay::DelayedEnv::drain_transitions

use std::fmt;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};

use crate::delay::Transition;
use crate::env::TaskRng;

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

    fn validate(&self) -> Result<(), String> {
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

fn describe_mismatches(mismatches: &[ConfigMismatch]) -> String {
    let parts: Vec<String> = mismatches.iter().map(ToString::to_string).collect();
    parts.join("; ")
}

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

const MAGIC: &[u8; 8] = b"DLREPLAY";
const END: &[u8; 8] = b"DLRP-END";
const VERSION: u32 = 2;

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

/// A batch of sequences, every array laid out [batch][time][...].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Batch {
    /// Sequences in the batch.
    pub batch: usize,
    /// Steps per sequence.
    pub seq_len: usize,
    pub obs_dim: usize,
    pub frame_len: usize,
    pub action_dim: usize,
    pub max_delay: usize,
    /// [batch][seq_len][obs_dim]
    pub obs: Vec<f32>,
    /// [batch][seq_len][frame_len]: camera pictures, for pixel observations.
    pub frames: Vec<u8>,
    /// [batch][seq_len][action_dim]: the action taken at each observation.
    pub action: Vec<f32>,
    /// [batch][seq_len]: the reward that led to each observation.
    pub reward: Vec<f32>,
    /// [batch][seq_len], 0 or 1; 1 on every sequence's first step.
    pub is_first: Vec<f32>,
    /// [batch][seq_len], 0 or 1.
    pub is_last: Vec<f32>,
    /// [batch][seq_len], 0 or 1.
    pub is_terminal: Vec<f32>,
    /// [batch][seq_len][max_delay * action_dim]
    pub action_next: Vec<f32>,
    /// [batch][seq_len]: the steps each observation took to arrive.
    pub delay: Vec<u32>,
    /// [batch][seq_len]: the environment time of each observation.
    pub time: Vec<u64>,
    /// [batch]: the stream each sequence comes from.
    pub stream: Vec<usize>,
    /// [batch]: the index of each sequence's first step among all steps
    /// ever inserted into its stream (0 = the stream's first step).
    pub start: Vec<u64>,
}

impl Batch {
    /// The flat index of step `t` of sequence `b` in the per-step arrays.
    pub fn index(&self, b: usize, t: usize) -> usize {
        debug_assert!(b < self.batch && t < self.seq_len);
        b * self.seq_len + t
    }

    pub fn obs_at(&self, b: usize, t: usize) -> &[f32] {
        let i = self.index(b, t);
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    pub fn frame_at(&self, b: usize, t: usize) -> &[u8] {
        let i = self.index(b, t);
        &self.frames[i * self.frame_len..(i + 1) * self.frame_len]
    }

    /// What the agent reads at every step, as numbers, [batch][seq_len][input]:
    /// the observation vectors (borrowed), or the frames' bytes (0 to 255).
    pub fn inputs(&self) -> (std::borrow::Cow<'_, [f32]>, usize) {
        if self.frame_len == 0 {
            (std::borrow::Cow::Borrowed(&self.obs), self.obs_dim)
        } else {
            (self.frames.iter().map(|&v| f32::from(v)).collect(), self.frame_len)
        }
    }

    pub fn action_at(&self, b: usize, t: usize) -> &[f32] {
        let i = self.index(b, t);
        &self.action[i * self.action_dim..(i + 1) * self.action_dim]
    }

    pub fn action_next_at(&self, b: usize, t: usize) -> &[f32] {
        let n = self.max_delay * self.action_dim;
        let i = self.index(b, t);
        &self.action_next[i * n..(i + 1) * n]
    }

    /// Sets the shape; the vectors only allocate when they grow.
    fn reshape(&mut self, config: &ReplayConfig, batch: usize, seq_len: usize) {
        let steps = batch * seq_len;
        self.batch = batch;
        self.seq_len = seq_len;
        self.obs_dim = config.obs_dim;
        self.frame_len = config.frame_len;
        self.action_dim = config.action_dim;
        self.max_delay = config.max_delay;
        self.obs.resize(steps * config.obs_dim, 0.0);
        self.frames.resize(steps * config.frame_len, 0);
        self.action.resize(steps * config.action_dim, 0.0);
        self.reward.resize(steps, 0.0);
        self.is_first.resize(steps, 0.0);
        self.is_last.resize(steps, 0.0);
        self.is_terminal.resize(steps, 0.0);
        self.action_next.resize(steps * config.action_next_dim(), 0.0);
        self.delay.resize(steps, 0);
        self.time.resize(steps, 0);
        self.stream.resize(batch, 0);
        self.start.resize(batch, 0);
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

    /// `batch` sequences of `seq_len` steps, or `None` while no stream holds
    /// `seq_len` steps.
    ///
    /// # Panics
    ///
    /// If `seq_len` is 0.
    pub fn sample(&mut self, batch: usize, seq_len: usize) -> Option<Batch> {
        let mut out = Batch::default();
        self.sample_into(&mut out, batch, seq_len).then_some(out)
    }

    /// Like [`Replay::sample`], into a batch the caller keeps (it allocates
    /// only when it has to grow). Returns false, leaving `out` and the
    /// generator untouched, while no stream holds `seq_len` steps.
    ///
    /// # Panics
    ///
    /// If `seq_len` is 0.
    pub fn sample_into(&mut self, out: &mut Batch, batch: usize, seq_len: usize) -> bool {
        assert!(seq_len > 0, "a sampled sequence needs at least one step");
        let total = self.valid_starts(seq_len);
        if total == 0 {
            return false;
        }
        out.reshape(&self.config, batch, seq_len);
        for b in 0..batch {
            let mut pick = self.rng.random_range(0..total);
            let mut stream = 0;
            while pick >= self.streams[stream].starts(seq_len) {
                pick -= self.streams[stream].starts(seq_len);
                stream += 1;
            }
            self.copy_sequence(out, b, stream, pick as usize);
        }
        self.sequences_sampled += batch as u64;
        true
    }

    /// Copies the `out.seq_len` steps from kept step `from` of `stream` into
    /// row `b` of `out`.
    fn copy_sequence(&self, out: &mut Batch, b: usize, stream: usize, from: usize) {
        let s = &self.streams[stream];
        let seq_len = out.seq_len;
        let (obs_dim, action_dim, next_dim) = (
            self.config.obs_dim,
            self.config.action_dim,
            self.config.action_next_dim(),
        );
        out.stream[b] = stream;
        out.start[b] = s.inserted - s.len as u64 + from as u64;
        let mut row = b * seq_len;
        for (at, count) in s.segments(from, seq_len) {
            let rows = row..row + count;
            let ring = at..at + count;
            let scaled = |range: &std::ops::Range<usize>, dim: usize| range.start * dim..range.end * dim;
            out.obs[scaled(&rows, obs_dim)].copy_from_slice(&s.obs[scaled(&ring, obs_dim)]);
            let frame_len = self.config.frame_len;
            out.frames[scaled(&rows, frame_len)].copy_from_slice(&s.frames[scaled(&ring, frame_len)]);
            out.action[scaled(&rows, action_dim)].copy_from_slice(&s.action[scaled(&ring, action_dim)]);
            out.action_next[scaled(&rows, next_dim)].copy_from_slice(&s.action_next[scaled(&ring, next_dim)]);
            out.reward[rows.clone()].copy_from_slice(&s.reward[ring.clone()]);
            out.delay[rows.clone()].copy_from_slice(&s.delay[ring.clone()]);
            out.time[rows.clone()].copy_from_slice(&s.time[ring.clone()]);
            for (i, &flags) in rows.zip(&s.flags[ring]) {
                out.is_first[i] = f32::from(flags & FIRST);
                out.is_last[i] = f32::from((flags & LAST) >> 1);
                out.is_terminal[i] = f32::from((flags & TERMINAL) >> 2);
            }
            row += count;
        }
        out.is_first[b * seq_len] = 1.0;
    }

    /// Writes the replay to `path` (format in the module documentation),
    /// through a temporary file beside it (`path` + `.tmp`) that is renamed
    /// into place once complete.
    pub fn save(&self, path: &Path) -> Result<(), ReplayError> {
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let io_error = |path: &Path| {
            let path = path.to_path_buf();
            move |source| ReplayError::Io { path, source }
        };
        let file = File::create(&tmp).map_err(io_error(&tmp))?;
        let mut writer = BufWriter::with_capacity(1 << 20, file);
        self.write_to(&mut writer).map_err(io_error(&tmp))?;
        let file = writer.into_inner().map_err(|e| io_error(&tmp)(e.into_error()))?;
        file.sync_all().map_err(io_error(&tmp))?;
        drop(file);
        std::fs::rename(&tmp, path).map_err(io_error(path))
    }

    fn write_to(&self, w: &mut impl Write) -> io::Result<()> {
        let mut buf = Vec::with_capacity(CHUNK * 8);
        let c = &self.config;
        w.write_all(MAGIC)?;
        w.write_all(&VERSION.to_le_bytes())?;
        for value in [c.capacity, c.obs_dim, c.action_dim, c.max_delay, c.streams, c.frame_len] {
            w.write_all(&(value as u64).to_le_bytes())?;
        }
        w.write_all(&self.rng.get_seed())?;
        w.write_all(&self.rng.get_stream().to_le_bytes())?;
        w.write_all(&self.rng.get_word_pos().to_le_bytes())?;
        w.write_all(&self.episodes.to_le_bytes())?;
        w.write_all(&self.sequences_sampled.to_le_bytes())?;
        for s in &self.streams {
            w.write_all(&(s.len as u64).to_le_bytes())?;
            w.write_all(&s.inserted.to_le_bytes())?;
            let segments = s.segments(0, s.len);
            let each = |dim: usize| segments.map(|(at, count)| at * dim..(at + count) * dim);
            for range in each(1) {
                write_values(w, &s.time[range], &mut buf)?;
            }
            for range in each(c.obs_dim) {
                write_values(w, &s.obs[range], &mut buf)?;
            }
            for range in each(c.frame_len) {
                w.write_all(&s.frames[range])?;
            }
            for range in each(c.action_dim) {
                write_values(w, &s.action[range], &mut buf)?;
            }
            for range in each(1) {
                write_values(w, &s.reward[range], &mut buf)?;
            }
            for range in each(1) {
                w.write_all(&s.flags[range])?;
            }
            for range in each(c.action_next_dim()) {
                write_values(w, &s.action_next[range], &mut buf)?;
            }
            for range in each(1) {
                write_values(w, &s.delay[range], &mut buf)?;
            }
        }
        w.write_all(END)
    }

    /// Reads a replay written by [`Replay::save`].
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let file = File::open(path).map_err(|source| ReplayError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut r = Reader {
            inner: BufReader::with_capacity(1 << 20, file),
            path: path.to_path_buf(),
            stream: None,
            buf: Vec::with_capacity(CHUNK * 8),
        };
        let mut magic = [0; 8];
        r.read(&mut magic, "the header")?;
        if &magic != MAGIC {
            return Err(ReplayError::Magic { path: r.path });
        }
        let version = u32::from_le_bytes(r.array("the header")?);
        if !(1..=VERSION).contains(&version) {
            return Err(ReplayError::Version {
                path: r.path,
                found: version,
                supported: VERSION,
            });
        }
        // Version 1 has no frames.
        let mut sizes = [0; 6];
        let stored = if version == 1 { 5 } else { 6 };
        for size in &mut sizes[..stored] {
            let value = u64::from_le_bytes(r.array("the configuration")?);
            *size = usize::try_from(value).map_err(|_| r.corrupt(format!("size {value} is too large")))?;
        }
        let [capacity, obs_dim, action_dim, max_delay, streams, frame_len] = sizes;
        let config = ReplayConfig {
            capacity,
            obs_dim,
            action_dim,
            max_delay,
            streams,
            frame_len,
        };
        let mut replay = Replay::new(config, 0).map_err(|e| r.corrupt(e.to_string()))?;
        let seed: [u8; 32] = r.array("the generator state")?;
        let rng_stream = u64::from_le_bytes(r.array("the generator state")?);
        let word_pos = u128::from_le_bytes(r.array("the generator state")?);
        replay.rng = TaskRng::from_seed(seed);
        replay.rng.set_stream(rng_stream);
        replay.rng.set_word_pos(word_pos);
        replay.episodes = u64::from_le_bytes(r.array("the counters")?);
        replay.sequences_sampled = u64::from_le_bytes(r.array("the counters")?);

        for (index, s) in replay.streams.iter_mut().enumerate() {
            r.stream = Some(index);
            let len = u64::from_le_bytes(r.array("the stream header")?);
            let inserted = u64::from_le_bytes(r.array("the stream header")?);
            if len > s.capacity as u64 || len > inserted || (inserted > len && len != s.capacity as u64) {
                return Err(r.corrupt(format!(
                    "stream {index} claims {len} steps kept of {inserted} inserted, with room for {}",
                    s.capacity
                )));
            }
            let len = len as usize;
            s.len = len;
            s.write = len % s.capacity;
            s.inserted = inserted;
            r.values(&mut s.time[..len], "the times")?;
            r.values(&mut s.obs[..len * obs_dim], "the observations")?;
            r.read(&mut s.frames[..len * frame_len], "the frames")?;
            r.values(&mut s.action[..len * action_dim], "the actions")?;
            r.values(&mut s.reward[..len], "the rewards")?;
            r.read(&mut s.flags[..len], "the flags")?;
            r.values(&mut s.action_next[..len * config.action_next_dim()], "action_next")?;
            r.values(&mut s.delay[..len], "the delays")?;
            if let Some(step) = s.flags[..len].iter().position(|&f| f & !(FIRST | LAST | TERMINAL) != 0) {
                return Err(r.corrupt(format!("stream {index} step {step} has flags {}", s.flags[step])));
            }
            if let Some(step) = s.delay[..len].iter().position(|&d| d as usize > max_delay) {
                return Err(r.corrupt(format!(
                    "stream {index} step {step} has delay {}, more than max_delay {max_delay}",
                    s.delay[step]
                )));
            }
        }
        r.stream = None;
        let mut end = [0; 8];
        r.read(&mut end, "the end marker")?;
        if &end != END {
            return Err(r.corrupt("the end marker is missing".into()));
        }
        let mut extra = [0; 1];
        match r.inner.read(&mut extra) {
            Ok(0) => Ok(replay),
            Ok(_) => Err(r.corrupt("it goes on after the end marker".into())),
            Err(source) => Err(ReplayError::Io { path: r.path, source }),
        }
    }

    /// Reads a replay like [`Replay::load`], checking that it has the sizes
    /// this run expects ([`ReplayError::Mismatch`] lists every difference).
    pub fn load_matching(path: &Path, expected: &ReplayConfig) -> Result<Self, ReplayError> {
        let replay = Self::load(path)?;
        let mismatches = replay.config.mismatches(expected);
        if mismatches.is_empty() {
            Ok(replay)
        } else {
            Err(ReplayError::Mismatch {
                path: path.to_path_buf(),
                mismatches,
            })
        }
    }
}

/// Copies f64 values into f32 storage (representable values exactly).
fn narrow(dst: &mut [f32], src: &[f64]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = s as f32;
    }
}

/// Values converted per write or read call.
const CHUNK: usize = 1 << 14;

/// A number stored little-endian in a replay file.
trait Le: Copy {
    const SIZE: usize;
    fn put(self, buf: &mut Vec<u8>);
    fn get(bytes: &[u8]) -> Self;
}

macro_rules! le {
    ($($t:ty),*) => {$(
        impl Le for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn put(self, buf: &mut Vec<u8>) {
                buf.extend_from_slice(&self.to_le_bytes());
            }
            fn get(bytes: &[u8]) -> Self {
                <$t>::from_le_bytes(bytes.try_into().expect("a chunk of the type's size"))
            }
        }
    )*};
}
le!(f32, u32, u64);

fn write_values<T: Le>(w: &mut impl Write, values: &[T], buf: &mut Vec<u8>) -> io::Result<()> {
    for chunk in values.chunks(CHUNK) {
        buf.clear();
        for &v in chunk {
            v.put(buf);
        }
        w.write_all(buf)?;
    }
    Ok(())
}

struct Reader<R> {
    inner: R,
    path: PathBuf,
    /// The stream being read, for messages.
    stream: Option<usize>,
    buf: Vec<u8>,
}

impl<R: Read> Reader<R> {
    fn error(&self, source: io::Error, what: &str) -> ReplayError {
        if source.kind() == io::ErrorKind::UnexpectedEof {
            ReplayError::Truncated {
                path: self.path.clone(),
                what: match self.stream {
                    Some(stream) => format!("{what} of stream {stream}"),
                    None => what.to_string(),
                },
            }
        } else {
            ReplayError::Io {
                path: self.path.clone(),
                source,
            }
        }
    }

    fn corrupt(&self, message: String) -> ReplayError {
        ReplayError::Corrupt {
            path: self.path.clone(),
            message,
        }
    }

    fn read(&mut self, dst: &mut [u8], what: &str) -> Result<(), ReplayError> {
        self.inner.read_exact(dst).map_err(|e| self.error(e, what))
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], ReplayError> {
        let mut bytes = [0; N];
        self.read(&mut bytes, what)?;
        Ok(bytes)
    }

    fn values<T: Le>(&mut self, dst: &mut [T], what: &str) -> Result<(), ReplayError> {
        let mut buf = std::mem::take(&mut self.buf);
        for chunk in dst.chunks_mut(CHUNK) {
            buf.resize(chunk.len() * T::SIZE, 0);
            if let Err(e) = self.inner.read_exact(&mut buf) {
                return Err(self.error(e, what));
            }
            for (v, bytes) in chunk.iter_mut().zip(buf.chunks_exact(T::SIZE)) {
                *v = T::get(bytes);
            }
        }
        self.buf = buf;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use proptest::prelude::*;

    use super::*;

    /// An owned transition.
    #[derive(Clone, Debug)]
    struct Step {
        time: usize,
        obs: Vec<f64>,
        action: Vec<f64>,
        reward: f64,
        is_first: bool,
        is_last: bool,
        is_terminal: bool,
        action_next: Vec<f64>,
        delay: usize,
    }

    impl Step {
        fn transition(&self) -> Transition<'_> {
            Transition {
                time: self.time,
                obs: &self.obs,
                frame: &[],
                action: &self.action,
                reward: self.reward,
                is_first: self.is_first,
                is_last: self.is_last,
                is_terminal: self.is_terminal,
                action_next: &self.action_next,
                delay: self.delay,
            }
        }
    }

    /// obs_dim 2, action_dim 1, max_delay 2.
    fn config(capacity: usize, streams: usize) -> ReplayConfig {
        ReplayConfig {
            capacity,
            obs_dim: 2,
            action_dim: 1,
            max_delay: 2,
            streams,
            frame_len: 0,
        }
    }

    /// Step `n` of stream `stream` in one endless episode: obs [stream, n],
    /// action [n + 0.5], reward -n, action_next [n, n + 0.25], delay n % 3.
    fn step(stream: usize, n: usize) -> Step {
        let x = n as f64;
        Step {
            time: n,
            obs: vec![stream as f64, x],
            action: vec![x + 0.5],
            reward: -x,
            is_first: n == 0,
            is_last: false,
            is_terminal: false,
            action_next: vec![x, x + 0.25],
            delay: n % 3,
        }
    }

    fn fill(replay: &mut Replay, stream: usize, steps: std::ops::Range<usize>) {
        for n in steps {
            replay.insert(stream, &step(stream, n).transition()).unwrap();
        }
    }

    /// The times at which sampled sequences start, over `draws` sequences.
    fn starts(replay: &mut Replay, seq_len: usize, draws: usize) -> BTreeSet<u64> {
        let batch = replay.sample(draws, seq_len).expect("enough steps");
        (0..draws).map(|b| batch.time[batch.index(b, 0)]).collect()
    }

    /// Every row of `batch` holds consecutive steps of the endless episode
    /// of `step`, starting at its `start`.
    fn assert_consecutive(batch: &Batch) {
        for b in 0..batch.batch {
            let stream = batch.stream[b];
            for t in 0..batch.seq_len {
                let n = batch.start[b] as usize + t;
                let i = batch.index(b, t);
                assert_eq!(batch.time[i], n as u64, "row {b} step {t}");
                assert_eq!(batch.obs_at(b, t), &[stream as f32, n as f32]);
                assert_eq!(batch.action_at(b, t), &[n as f32 + 0.5]);
                assert_eq!(batch.reward[i], -(n as f32));
                assert_eq!(batch.action_next_at(b, t), &[n as f32, n as f32 + 0.25]);
                assert_eq!(batch.delay[i], (n % 3) as u32);
            }
        }
    }

    #[test]
    fn no_sequence_until_a_stream_holds_seq_len_steps() {
        let mut replay = Replay::new(config(10, 1), 0).unwrap();
        assert!(replay.sample(16, 1).is_none());
        fill(&mut replay, 0, 0..3);
        assert_eq!(replay.valid_starts(4), 0);
        assert!(!replay.can_sample(4));
        assert!(replay.sample(16, 4).is_none());
        fill(&mut replay, 0, 3..4);
        assert_eq!(replay.valid_starts(4), 1);
        assert_eq!(starts(&mut replay, 4, 100), BTreeSet::from([0]));
    }

    #[test]
    fn starts_before_wrap_around() {
        // Capacity 10, 7 steps (times 0..=6), length 4: starts 0..=3.
        let mut replay = Replay::new(config(10, 1), 1).unwrap();
        fill(&mut replay, 0, 0..7);
        assert_eq!(replay.valid_starts(4), 4);
        assert_eq!(starts(&mut replay, 4, 2000), (0..=3).collect());
        // Full (times 0..=9): starts 0..=6.
        fill(&mut replay, 0, 7..10);
        assert_eq!(replay.len(), 10);
        assert_eq!(replay.valid_starts(4), 7);
        assert_eq!(starts(&mut replay, 4, 2000), (0..=6).collect());
        // A sequence as long as the stream starts only at the oldest step;
        // a longer one nowhere.
        assert_eq!(starts(&mut replay, 10, 100), BTreeSet::from([0]));
        assert!(replay.sample(1, 11).is_none());
    }

    #[test]
    fn starts_after_wrap_around() {
        // Capacity 10, 13 steps: times 0..=2 overwritten, 3..=12 kept at
        // ring slots 3..=9 then 0..=2, next write at slot 3. Length 4:
        // starts 3..=9; 10, 11, 12 would run into the write position.
        let mut replay = Replay::new(config(10, 1), 2).unwrap();
        fill(&mut replay, 0, 0..13);
        assert_eq!(replay.len(), 10);
        assert_eq!(replay.steps_inserted(), 13);
        assert_eq!(replay.valid_starts(4), 7);
        assert_eq!(starts(&mut replay, 4, 2000), (3..=9).collect());
        // Sequences starting at 7, 8, 9 wrap around the ring's end and are
        // still consecutive.
        let batch = replay.sample(500, 4).unwrap();
        assert!((0..500).any(|b| batch.start[b] == 9));
        assert_consecutive(&batch);
        // 20 steps: 10..=19 kept, starts 10..=16.
        fill(&mut replay, 0, 13..20);
        assert_eq!(starts(&mut replay, 4, 2000), (10..=16).collect());
        assert_eq!(starts(&mut replay, 10, 100), BTreeSet::from([10]));
    }

    #[test]
    fn is_first_is_forced_on_the_first_step_only_in_the_batch() {
        // Episode A: times 0..=4, terminal at 4; episode B: times 0..=4.
        let mut replay = Replay::new(config(10, 1), 3).unwrap();
        for episode in 0..2 {
            for n in 0..5 {
                let mut s = step(0, n);
                s.is_last = episode == 0 && n == 4;
                s.is_terminal = s.is_last;
                replay.insert(0, &s.transition()).unwrap();
            }
        }
        let batch = replay.sample(2000, 4).unwrap();
        let mut seen = BTreeSet::new();
        for b in 0..batch.batch {
            let start = batch.start[b] as usize;
            seen.insert(start);
            let row = |field: &[f32]| -> Vec<f32> { (0..4).map(|t| field[batch.index(b, t)]).collect() };
            // Stored: is_first at steps 0 and 5, is_last and is_terminal at 4.
            let first: Vec<f32> = (start..start + 4)
                .map(|n| f32::from(u8::from(n == 0 || n == 5 || n == start)))
                .collect();
            let last: Vec<f32> = (start..start + 4).map(|n| f32::from(u8::from(n == 4))).collect();
            assert_eq!(row(&batch.is_first), first, "start {start}");
            assert_eq!(row(&batch.is_last), last, "start {start}");
            assert_eq!(row(&batch.is_terminal), last, "start {start}");
        }
        assert_eq!(seen, (0..=6).collect());
        // Start 2 crosses the boundary: [1, 0, 0, 1] (forced, stored).
        let b = (0..batch.batch).find(|&b| batch.start[b] == 2).unwrap();
        assert_eq!(
            (0..4).map(|t| batch.is_first[batch.index(b, t)]).collect::<Vec<_>>(),
            [1.0, 0.0, 0.0, 1.0]
        );
        assert_eq!(replay.stats().episodes, 2);
    }

    #[test]
    fn values_round_trip_to_f32() {
        let mut replay = Replay::new(config(4, 1), 4).unwrap();
        let s = Step {
            time: 7,
            obs: vec![0.5, -1.25e-3],
            action: vec![-3.0],
            reward: 1024.125,
            is_first: true,
            is_last: true,
            is_terminal: false,
            action_next: vec![f64::from(f32::MAX), 2f64.powi(-20)],
            delay: 2,
        };
        replay.insert(0, &s.transition()).unwrap();
        let batch = replay.sample(1, 1).unwrap();
        // Representable values exactly, others rounded as `as f32` does.
        assert_eq!(batch.obs, [0.5, -1.25e-3_f64 as f32]);
        assert_eq!(batch.action, [-3.0]);
        assert_eq!(batch.reward, [1024.125]);
        assert_eq!(batch.action_next, [f32::MAX, 2f32.powi(-20)]);
        assert_eq!(batch.delay, [2]);
        assert_eq!(batch.time, [7]);
        assert_eq!(
            (batch.is_first[0], batch.is_last[0], batch.is_terminal[0]),
            (1.0, 1.0, 0.0)
        );
        assert_eq!((batch.obs_dim, batch.action_dim, batch.max_delay), (2, 1, 2));
    }

    #[test]
    fn action_next_and_delay_are_stored_per_step() {
        let mut replay = Replay::new(config(30, 1), 5).unwrap();
        fill(&mut replay, 0, 0..25);
        let batch = replay.sample(200, 5).unwrap();
        assert_consecutive(&batch);
        let delays: BTreeSet<u32> = batch.delay.iter().copied().collect();
        assert_eq!(delays, BTreeSet::from([0, 1, 2]));
    }

    #[test]
    fn streams_are_kept_apart_and_sampled_by_their_data() {
        // Capacity 10 over 2 streams: 5 each.
        let mut replay = Replay::new(config(10, 2), 6).unwrap();
        assert_eq!(
            (replay.config().stream_capacity(0), replay.config().stream_capacity(1)),
            (5, 5)
        );
        for n in 0..7 {
            fill(&mut replay, 0, n..n + 1);
            if n < 3 {
                fill(&mut replay, 1, n..n + 1);
            }
        }
        assert_eq!((replay.stream_len(0), replay.stream_len(1)), (5, 3));
        // Length 3: stream 0 keeps 2..=6 (starts 2, 3, 4), stream 1 keeps
        // 0..=2 (start 0): 4 starts, stream 1 drawn a quarter of the time.
        assert_eq!(replay.valid_starts(3), 4);
        let batch = replay.sample(4000, 3).unwrap();
        assert_consecutive(&batch);
        let from_1 = batch.stream.iter().filter(|&&s| s == 1).count();
        assert!((850..1150).contains(&from_1), "{from_1} of 4000 from stream 1");
        let starts: BTreeSet<(usize, u64)> = (0..4000).map(|b| (batch.stream[b], batch.start[b])).collect();
        assert_eq!(starts, BTreeSet::from([(0, 2), (0, 3), (0, 4), (1, 0)]));
    }

    #[test]
    fn capacity_is_split_exactly() {
        let mut replay = Replay::new(config(11, 3), 7).unwrap();
        for stream in 0..3 {
            fill(&mut replay, stream, 0..10);
        }
        assert_eq!(
            (replay.stream_len(0), replay.stream_len(1), replay.stream_len(2)),
            (4, 4, 3)
        );
        assert_eq!((replay.len(), replay.capacity(), replay.steps_inserted()), (11, 11, 30));
    }

    #[test]
    fn the_same_seed_gives_the_same_batches() {
        let make = |seed| {
            let mut replay = Replay::new(config(20, 2), seed).unwrap();
            fill(&mut replay, 0, 0..30);
            fill(&mut replay, 1, 0..8);
            replay
        };
        let (mut a, mut b, mut c) = (make(11), make(11), make(12));
        let mut differs = false;
        for _ in 0..5 {
            let (x, y, z) = (
                a.sample(16, 4).unwrap(),
                b.sample(16, 4).unwrap(),
                c.sample(16, 4).unwrap(),
            );
            assert_eq!(x, y);
            differs |= x != z;
        }
        assert!(differs, "another seed gives other batches");
    }

    #[test]
    fn sample_into_reuses_the_batch() {
        let mut replay = Replay::new(config(20, 1), 8).unwrap();
        let mut out = Batch::default();
        assert!(!replay.sample_into(&mut out, 4, 3));
        assert_eq!(out, Batch::default());
        fill(&mut replay, 0, 0..20);
        assert!(replay.sample_into(&mut out, 16, 4));
        let pointer = out.obs.as_ptr();
        assert!(replay.sample_into(&mut out, 8, 4));
        assert_eq!(out.obs.as_ptr(), pointer);
        assert_eq!(
            (out.batch, out.seq_len, out.obs.len(), out.is_first.len()),
            (8, 4, 64, 32)
        );
        assert_eq!((out.stream.len(), out.start.len()), (8, 8));
        assert_consecutive(&out);
        assert_eq!(replay.stats().sequences_sampled, 24);
    }

    #[test]
    fn wrong_transitions_are_refused_and_not_stored() {
        let mut replay = Replay::new(config(20, 2), 9).unwrap();
        fill(&mut replay, 0, 0..3);
        let mut bad = step(0, 3);
        bad.obs.push(1.0);
        let err = replay.insert(0, &bad.transition()).unwrap_err();
        assert!(
            matches!(
                err,
                ReplayError::Shape {
                    field: "obs",
                    expected: 2,
                    got: 3
                }
            ),
            "{err}"
        );
        assert_eq!(
            err.to_string(),
            "transition field `obs` has 3 values, the replay stores 2"
        );
        let mut bad = step(0, 3);
        bad.action.clear();
        let err = replay.insert(0, &bad.transition()).unwrap_err();
        assert!(
            matches!(
                err,
                ReplayError::Shape {
                    field: "action",
                    expected: 1,
                    got: 0
                }
            ),
            "{err}"
        );
        let mut bad = step(0, 3);
        bad.action_next.pop();
        let err = replay.insert(0, &bad.transition()).unwrap_err();
        assert!(
            matches!(
                err,
                ReplayError::Shape {
                    field: "action_next",
                    expected: 2,
                    got: 1
                }
            ),
            "{err}"
        );
        let mut bad = step(0, 3);
        bad.delay = 3;
        let err = replay.insert(0, &bad.transition()).unwrap_err();
        assert_eq!(
            err.to_string(),
            "transition delay 3 exceeds the replay's maximum delay 2"
        );
        let err = replay.insert(2, &step(0, 3).transition()).unwrap_err();
        assert_eq!(err.to_string(), "stream 2 does not exist: the replay has 2 streams");
        // Time 5 does not continue time 2.
        let err = replay.insert(0, &step(0, 5).transition()).unwrap_err();
        assert!(matches!(
            err,
            ReplayError::Discontinuity {
                stream: 0,
                previous: 2,
                ended: false,
                time: 5
            }
        ));
        assert_eq!(replay.len(), 3);
        // After the end of an episode only a first step may follow.
        let mut end = step(0, 3);
        end.is_last = true;
        replay.insert(0, &end.transition()).unwrap();
        let err = replay.insert(0, &step(0, 4).transition()).unwrap_err();
        assert_eq!(
            err.to_string(),
            "stream 0: a transition at time 4 that is not first does not continue the newest stored step \
             (time 3, which ended its episode)"
        );
        replay.insert(0, &step(0, 0).transition()).unwrap();
        // A first step may also abandon an episode, and an empty stream
        // takes any step.
        replay.insert(0, &step(0, 0).transition()).unwrap();
        replay.insert(1, &step(1, 40).transition()).unwrap();
        assert_eq!(replay.len(), 7);
    }

    #[test]
    fn bad_configurations_are_refused() {
        let err = Replay::new(config(10, 0), 0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid replay configuration: a replay needs at least one stream"
        );
        let err = Replay::new(config(2, 3), 0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid replay configuration: capacity 2 is less than one step for each of the 3 streams"
        );
        let huge = ReplayConfig {
            capacity: usize::MAX / 2,
            ..config(1, 1)
        };
        assert!(matches!(Replay::new(huge, 0), Err(ReplayError::Config(_))));
    }

    /// A replay with a wrapped stream 0 (13 steps into 5 slots) and a
    /// partly filled stream 1, that has sampled.
    fn used_replay() -> Replay {
        let mut replay = Replay::new(config(10, 2), 10).unwrap();
        fill(&mut replay, 0, 0..13);
        fill(&mut replay, 1, 0..4);
        for _ in 0..3 {
            replay.sample(16, 3).unwrap();
        }
        replay
    }

    #[test]
    fn a_saved_replay_continues_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.bin");
        let mut original = used_replay();
        original.save(&path).unwrap();
        assert!(!dir.path().join("replay.bin.tmp").exists());
        // 132 header bytes, 16 per stream, 8 at the end, 17 + 4 * 5 per step.
        let size = std::fs::metadata(&path).unwrap().len();
        assert_eq!(size, 132 + 2 * 16 + 8 + 9 * 37);
        let mut loaded = Replay::load_matching(&path, original.config()).unwrap();
        assert_eq!(loaded.stats(), original.stats());
        assert_eq!((loaded.stream_len(0), loaded.stream_len(1)), (5, 4));
        for _ in 0..5 {
            assert_eq!(loaded.sample(16, 3), original.sample(16, 3));
        }
        // Inserting on (past the ring's end) keeps both the same.
        for replay in [&mut original, &mut loaded] {
            fill(replay, 0, 13..17);
            fill(replay, 1, 4..9);
        }
        for _ in 0..5 {
            let batch = original.sample(16, 4).unwrap();
            assert_consecutive(&batch);
            assert_eq!(loaded.sample(16, 4).unwrap(), batch);
        }
        assert_eq!(loaded.stats(), original.stats());
        // Saving again overwrites the file.
        loaded.save(&path).unwrap();
        assert_eq!(Replay::load(&path).unwrap().stats(), loaded.stats());
    }

    #[test]
    fn frames_are_kept_as_bytes_and_survive_a_save() {
        let config = ReplayConfig {
            obs_dim: 0,
            frame_len: 6,
            ..config(8, 1)
        };
        assert_eq!(config.bytes_per_step(), 17 + 6 + 4 * 3);
        let mut replay = Replay::new(config, 3).unwrap();
        for n in 0..5 {
            let frame: Vec<u8> = (0..6).map(|i| (40 * n + i) as u8).collect();
            let step = Step {
                obs: vec![],
                ..step(0, n)
            };
            let transition = Transition {
                frame: &frame,
                ..step.transition()
            };
            replay.insert(0, &transition).unwrap();
        }
        // A frame of the wrong size is refused.
        let step = Step {
            obs: vec![],
            ..step(0, 5)
        };
        let error = replay
            .insert(
                0,
                &Transition {
                    frame: &[1, 2],
                    ..step.transition()
                },
            )
            .unwrap_err();
        assert!(error.to_string().contains("field `frame` has 2 values"), "{error}");

        let batch = replay.sample(2, 3).unwrap();
        for b in 0..2 {
            for t in 0..3 {
                let n = batch.time[batch.index(b, t)] as u8;
                assert_eq!(
                    batch.frame_at(b, t),
                    &[40 * n, 40 * n + 1, 40 * n + 2, 40 * n + 3, 40 * n + 4, 40 * n + 5]
                );
            }
        }
        // The agent reads the bytes as numbers.
        let (inputs, width) = batch.inputs();
        assert_eq!(width, 6);
        assert_eq!(
            inputs[..6],
            batch.frames[..6].iter().map(|&v| f32::from(v)).collect::<Vec<_>>()[..]
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frames.bin");
        replay.save(&path).unwrap();
        let mut loaded = Replay::load_matching(&path, &config).unwrap();
        assert_eq!(loaded.sample(4, 2), replay.sample(4, 2));
    }

    #[test]
    fn version_1_files_without_frames_still_load() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.bin");
        let original = used_replay();
        original.save(&path).unwrap();
        // Version 1: the same file without the sixth size (frame_len).
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[8..12].copy_from_slice(&1u32.to_le_bytes());
        bytes.drain(12 + 5 * 8..12 + 6 * 8);
        std::fs::write(&path, &bytes).unwrap();
        let loaded = Replay::load_matching(&path, original.config()).unwrap();
        assert_eq!(loaded.stats(), original.stats());
    }

    #[test]
    fn an_empty_replay_saves_and_loads() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.bin");
        let replay = Replay::new(config(6, 3), 5).unwrap();
        replay.save(&path).unwrap();
        let mut loaded = Replay::load(&path).unwrap();
        assert_eq!(loaded.config(), replay.config());
        assert!(loaded.is_empty());
        fill(&mut loaded, 2, 0..2);
        assert_eq!(loaded.stream_len(2), 2);
    }

    #[test]
    fn broken_files_are_refused_with_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.bin");
        used_replay().save(&path).unwrap();
        let good = std::fs::read(&path).unwrap();
        let broken = dir.path().join("broken.bin");
        let load = |bytes: &[u8]| {
            std::fs::write(&broken, bytes).unwrap();
            Replay::load(&broken).unwrap_err()
        };
        let shown = broken.display().to_string();

        let missing = dir.path().join("missing.bin");
        let err = Replay::load(&missing).unwrap_err();
        assert!(matches!(err, ReplayError::Io { .. }));
        assert!(
            err.to_string().starts_with(&format!("{}: ", missing.display())),
            "{err}"
        );

        let mut bytes = good.clone();
        bytes[0] = b'X';
        assert_eq!(
            load(&bytes).to_string(),
            format!("{shown}: not a delaylab replay file (wrong magic bytes)")
        );
        let mut bytes = good.clone();
        bytes[8..12].copy_from_slice(&3u32.to_le_bytes());
        assert_eq!(
            load(&bytes).to_string(),
            format!("{shown}: replay file format version 3, this build reads versions 1 to 2")
        );

        // Cut anywhere: truncated, saying where.
        let truncated = |cut: usize| match load(&good[..cut]) {
            ReplayError::Truncated { what, .. } => what,
            other => panic!("cut at {cut}: {other}"),
        };
        assert_eq!(truncated(0), "the header");
        assert_eq!(truncated(20), "the configuration");
        assert_eq!(truncated(60), "the generator state");
        assert_eq!(truncated(132 + 8), "the stream header of stream 0");
        // Stream 0: 40 bytes of times, then 40 of observations.
        assert_eq!(truncated(148 + 50), "the observations of stream 0");
        assert_eq!(truncated(good.len() - 9), "the delays of stream 1");
        assert_eq!(truncated(good.len() - 1), "the end marker");
        for cut in 0..good.len() {
            assert!(
                matches!(load(&good[..cut]), ReplayError::Truncated { .. }),
                "cut at {cut}"
            );
        }
        assert_eq!(
            load(&good[..good.len() - 1]).to_string(),
            format!("{shown}: the replay file is truncated: it ends inside the end marker")
        );

        let mut bytes = good.clone();
        bytes.push(0);
        assert_eq!(
            load(&bytes).to_string(),
            format!("{shown}: the replay file is corrupt: it goes on after the end marker")
        );
        let mut bytes = good.clone();
        bytes[132..140].copy_from_slice(&6u64.to_le_bytes());
        assert_eq!(
            load(&bytes).to_string(),
            format!(
                "{shown}: the replay file is corrupt: stream 0 claims 6 steps kept of 13 inserted, with room for 5"
            )
        );
        let mut bytes = good.clone();
        bytes[44..52].copy_from_slice(&0u64.to_le_bytes());
        assert_eq!(
            load(&bytes).to_string(),
            format!(
                "{shown}: the replay file is corrupt: invalid replay configuration: a replay needs at least one stream"
            )
        );
    }

    #[test]
    fn a_replay_for_other_sizes_is_refused_saying_which() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.bin");
        used_replay().save(&path).unwrap();
        let expected = ReplayConfig {
            obs_dim: 3,
            max_delay: 4,
            ..config(10, 2)
        };
        let err = Replay::load_matching(&path, &expected).unwrap_err();
        let ReplayError::Mismatch { mismatches, .. } = &err else {
            panic!("{err}");
        };
        assert_eq!(
            mismatches,
            &[
                ConfigMismatch {
                    field: "obs_dim",
                    expected: 3,
                    found: 2
                },
                ConfigMismatch {
                    field: "max_delay",
                    expected: 4,
                    found: 2
                }
            ]
        );
        assert_eq!(
            err.to_string(),
            format!(
                "{}: the saved replay does not fit this run: obs_dim is 2 in the file, 3 expected; \
                 max_delay is 2 in the file, 4 expected",
                path.display()
            )
        );
    }

    #[test]
    fn saving_into_a_missing_folder_says_where() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nowhere").join("replay.bin");
        let err = used_replay().save(&path).unwrap_err();
        assert!(
            err.to_string().starts_with(&format!("{}.tmp: ", path.display())),
            "{err}"
        );
    }

    #[derive(Clone, Debug)]
    enum Op {
        /// Insert the next step of a stream; it ends its episode when
        /// `end` (terminal when `terminal`).
        Insert {
            stream: usize,
            end: bool,
            terminal: bool,
        },
        Sample {
            batch: usize,
            seq_len: usize,
        },
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            4 => (0usize..4, prop::bool::weighted(0.15), any::<bool>())
                .prop_map(|(stream, end, terminal)| Op::Insert { stream, end, terminal }),
            1 => (0usize..5, 1usize..9).prop_map(|(batch, seq_len)| Op::Sample { batch, seq_len }),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

        #[test]
        fn sampled_sequences_are_consecutive_steps_of_one_stream(
            streams in 1usize..4,
            extra in 0usize..30,
            seed in any::<u64>(),
            ops in prop::collection::vec(op(), 0..150),
        ) {
            let capacity = streams + extra;
            let mut replay = Replay::new(config(capacity, streams), seed).unwrap();
            // Every step ever inserted, per stream: (time, is_first, is_last, is_terminal).
            let mut history: Vec<Vec<(usize, bool, bool, bool)>> = vec![Vec::new(); streams];
            let mut out = Batch::default();
            for op in ops {
                match op {
                    Op::Insert { stream, end, terminal } => {
                        let stream = stream % streams;
                        let h = &mut history[stream];
                        let time = match h.last() {
                            Some(&(time, _, false, _)) => time + 1,
                            _ => 0,
                        };
                        let n = h.len();
                        let mut s = step(stream, n);
                        s.time = time;
                        s.is_first = time == 0;
                        s.is_last = end;
                        s.is_terminal = end && terminal;
                        replay.insert(stream, &s.transition()).unwrap();
                        h.push((time, s.is_first, s.is_last, s.is_terminal));
                    }
                    Op::Sample { batch, seq_len } => {
                        let kept: Vec<usize> =
                            (0..streams).map(|s| history[s].len().min(replay.config().stream_capacity(s))).collect();
                        let valid: usize = kept.iter().map(|&k| (k + 1).saturating_sub(seq_len)).sum();
                        prop_assert_eq!(replay.valid_starts(seq_len), valid as u64);
                        let sampled = replay.sample_into(&mut out, batch, seq_len);
                        prop_assert_eq!(sampled, valid > 0);
                        if !sampled {
                            continue;
                        }
                        prop_assert_eq!((out.batch, out.seq_len), (batch, seq_len));
                        for b in 0..batch {
                            let stream = out.stream[b];
                            let start = out.start[b] as usize;
                            let inserted = history[stream].len();
                            // Within the kept steps, not past the newest.
                            prop_assert!(start >= inserted - kept[stream]);
                            prop_assert!(start + seq_len <= inserted);
                            for t in 0..seq_len {
                                let n = start + t;
                                let i = out.index(b, t);
                                let (time, first, last, terminal) = history[stream][n];
                                prop_assert_eq!(out.obs_at(b, t), &[stream as f32, n as f32][..]);
                                prop_assert_eq!(out.time[i], time as u64);
                                prop_assert_eq!(out.is_first[i], f32::from(u8::from(first || t == 0)));
                                prop_assert_eq!(out.is_last[i], f32::from(u8::from(last)));
                                prop_assert_eq!(out.is_terminal[i], f32::from(u8::from(terminal)));
                                prop_assert_eq!(out.delay[i], (n % 3) as u32);
                            }
                        }
                    }
                }
            }
            let inserted: usize = history.iter().map(Vec::len).sum();
            prop_assert_eq!(replay.steps_inserted(), inserted as u64);
            prop_assert!(replay.len() <= capacity);
        }
    }
}
