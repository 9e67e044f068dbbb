//! The replay's inserting and sampling; the file format's tests are in
//! `file.rs`. The helpers here serve both.

use std::collections::BTreeSet;

use proptest::prelude::*;

use super::*;
use crate::replay::sample::Batch;

/// An owned transition.
#[derive(Clone, Debug)]
pub(super) struct Step {
    pub(super) time: usize,
    pub(super) obs: Vec<f64>,
    pub(super) action: Vec<f64>,
    pub(super) reward: f64,
    pub(super) is_first: bool,
    pub(super) is_last: bool,
    pub(super) is_terminal: bool,
    pub(super) action_next: Vec<f64>,
    pub(super) delay: usize,
}

impl Step {
    pub(super) fn transition(&self) -> Transition<'_> {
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
pub(super) fn config(capacity: usize, streams: usize) -> ReplayConfig {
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
pub(super) fn step(stream: usize, n: usize) -> Step {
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

pub(super) fn fill(replay: &mut Replay, stream: usize, steps: std::ops::Range<usize>) {
    for n in steps {
        replay.insert(stream, &step(stream, n).transition()).unwrap();
    }
}

/// The times at which sampled sequences start, over `draws` sequences.
pub(super) fn starts(replay: &mut Replay, seq_len: usize, draws: usize) -> BTreeSet<u64> {
    let batch = replay.sample(draws, seq_len).expect("enough steps");
    (0..draws).map(|b| batch.time[batch.index(b, 0)]).collect()
}

/// Every row of `batch` holds consecutive steps of the endless episode
/// of `step`, starting at its `start`.
pub(super) fn assert_consecutive(batch: &Batch) {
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
pub(super) fn used_replay() -> Replay {
    let mut replay = Replay::new(config(10, 2), 10).unwrap();
    fill(&mut replay, 0, 0..13);
    fill(&mut replay, 1, 0..4);
    for _ in 0..3 {
        replay.sample(16, 3).unwrap();
    }
    replay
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
