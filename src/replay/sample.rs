//! Sampling sequences for the world model.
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

use rand::RngExt;

use super::{FIRST, LAST, Replay, ReplayConfig, TERMINAL};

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

impl Replay {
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
}
