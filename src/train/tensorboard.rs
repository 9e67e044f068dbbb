//! TensorBoard event files: every row of `metrics.csv` also goes, as
//! scalars at the row's agent step, into `events.out.tfevents.TIME.HOST`
//! in the run folder, so `tensorboard --logdir runs/` plots every run.
//!
//! The format is TensorFlow's record file: per record, its length (u64,
//! little-endian), the masked CRC-32C of those 8 bytes, the record, the
//! masked CRC-32C of the record (mask: rotate right by 15, add 0xa282ead8).
//! Each record is an `Event` protocol buffer (tensorflow/core/util/
//! event.proto): the first holds `file_version` "brain.Event:2"; each row
//! one with a `Summary` of simple values. A resumed session writes a new
//! file that starts with `SessionLog.START` at the checkpoint's step, which
//! makes TensorBoard drop what an earlier session logged past it (the rows
//! metrics.csv drops too), and the earlier files are cut back to that step
//! ([`cut_back`]), so that readers that ignore the session log see each
//! (tag, step) once. The messages are declared here with `prost`'s
//! derive, field numbers as in the .proto files; CRC-32C is the `crc32c`
//! crate's.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

/// tensorflow.Event (the fields used).
#[derive(Clone, PartialEq, Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
    #[prost(message, optional, tag = "6")]
    pub session_log: Option<SessionLog>,
}

/// tensorflow.Summary.
#[derive(Clone, PartialEq, Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// tensorflow.Summary.Value with a simple (float) value.
#[derive(Clone, PartialEq, Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
}

/// tensorflow.SessionLog (status 1 is START).
#[derive(Clone, PartialEq, Message)]
pub struct SessionLog {
    #[prost(int32, tag = "1")]
    pub status: i32,
}

const SESSION_START: i32 = 1;

/// The CRC TensorFlow's record files store: CRC-32C, rotated and offset so
/// that a CRC of data holding CRCs is not degenerate.
pub fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One record, framed.
pub fn frame(record: &[u8]) -> Vec<u8> {
    let length = (record.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(record.len() + 16);
    out.extend_from_slice(&length);
    out.extend_from_slice(&masked_crc(&length).to_le_bytes());
    out.extend_from_slice(record);
    out.extend_from_slice(&masked_crc(record).to_le_bytes());
    out
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The records of an event file, up to the first damaged one (a file cut
/// off by a kill ends in a partial record).
pub fn records(bytes: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    let mut at = 0;
    while at + 12 <= bytes.len() {
        let length = &bytes[at..at + 8];
        let len = u64::from_le_bytes(length.try_into().expect("8 bytes")) as usize;
        let header_crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().expect("4 bytes"));
        let Some(end) = (at + 12).checked_add(len).filter(|&e| e + 4 <= bytes.len()) else {
            break;
        };
        let record = &bytes[at + 12..end];
        let crc = u32::from_le_bytes(bytes[end..end + 4].try_into().expect("4 bytes"));
        if header_crc != masked_crc(length) || crc != masked_crc(record) {
            break;
        }
        out.push(record);
        at = end + 4;
    }
    out
}

/// The largest event file cut back on resume.
const MAX_EVENTS_BYTES: u64 = 1 << 30;

/// Cuts the run's earlier event files back to `step`: the scalars an
/// earlier session logged past the checkpoint (and a damaged tail) go, so
/// that no reader sees two values at one (tag, step) once the resumed
/// session logs that stretch again. (The resumed file's `SessionLog.START`
/// says the same to TensorBoard's own loader, but not every reader heeds
/// it.) Each file is written anew and renamed over the old one.
pub fn cut_back(dir: &Path, step: u64) -> io::Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let is_events = name
            .to_str()
            .is_some_and(|n| n.starts_with("events.out.tfevents.") && !n.ends_with(".tmp"));
        // Only regular files of ours: a link is left as it is.
        if !is_events || !entry.file_type().is_ok_and(|t| t.is_file()) {
            continue;
        }
        let path = entry.path();
        let meta = entry.metadata()?;
        if meta.len() > MAX_EVENTS_BYTES {
            continue;
        }
        let bytes = std::fs::read(&path)?;
        let all = records(&bytes);
        let kept: Vec<&[u8]> = all
            .iter()
            .copied()
            .filter(|r| Event::decode(*r).is_ok_and(|e| e.summary.is_none() || e.step <= step as i64))
            .collect();
        let whole: usize = all.iter().map(|r| r.len() + 16).sum();
        if kept.len() == all.len() && whole == bytes.len() {
            continue;
        }
        let mut out = Vec::with_capacity(bytes.len());
        for record in kept {
            out.extend_from_slice(&frame(record));
        }
        super::metrics::replace_file(&path, &out)?;
    }
    Ok(())
}

/// An event file being written.
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

impl EventWriter {
    /// A new event file in `dir`; `resumed_at` is the step a resumed session
    /// starts from (TensorBoard then drops what was logged past it).
    pub fn create(dir: &Path, resumed_at: Option<u64>) -> io::Result<Self> {
        let wall = now();
        let host = crate::train::lock::host_name();
        // Never over an existing file: two sessions in one second (and one
        // process) get two names.
        static FILES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let (path, file) = loop {
            let n = FILES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let name = format!("events.out.tfevents.{}.{host}.{}.{n}", wall as u64, std::process::id());
            let path = dir.join(name);
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => break (path, file),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e),
            }
        };
        let mut writer = Self {
            out: BufWriter::new(file),
            path,
        };
        writer.record(&Event {
            wall_time: wall,
            file_version: Some("brain.Event:2".into()),
            ..Event::default()
        })?;
        if let Some(step) = resumed_at {
            writer.record(&Event {
                wall_time: wall,
                step: step as i64,
                session_log: Some(SessionLog { status: SESSION_START }),
                ..Event::default()
            })?;
        }
        writer.out.flush()?;
        Ok(writer)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, event: &Event) -> io::Result<()> {
        self.out.write_all(&frame(&event.encode_to_vec()))
    }

    /// The finite values of `scalars` at agent step `step`, as one event.
    pub fn scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> io::Result<()> {
        let value = scalars
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(tag, v)| SummaryValue {
                tag: tag.to_string(),
                simple_value: Some(*v as f32),
            })
            .collect();
        self.record(&Event {
            wall_time: now(),
            step: step as i64,
            summary: Some(Summary { value }),
            ..Event::default()
        })?;
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_masked_crc_and_the_framing_match_tensorflows() {
        // CRC-32C of "123456789" is 0xe3069283 (RFC 3720's check value).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // TensorFlow's mask of it: rotate right 15, add 0xa282ead8.
        assert_eq!(
            masked_crc(b"123456789"),
            0xe306_9283u32.rotate_right(15).wrapping_add(0xa282_ead8)
        );
        // TensorFlow's own writer frames an empty record as these 16 bytes
        // (length 0, masked CRC of 8 zero bytes, masked CRC of nothing).
        let framed = frame(&[]);
        assert_eq!(&framed[..8], &[0u8; 8]);
        assert_eq!(framed[8..12], masked_crc(&[0u8; 8]).to_le_bytes());
        assert_eq!(framed[12..16], masked_crc(&[]).to_le_bytes());
        assert_eq!(masked_crc(&[]), 0xa282_ead8, "CRC-32C of nothing is 0");
    }

    #[test]
    fn events_decode_back_with_their_step_tags_and_values() {
        let dir = tempfile::tempdir().unwrap();
        let mut writer = EventWriter::create(dir.path(), Some(200)).unwrap();
        writer
            .scalars(300, &[("eval_return", -150.5), ("actor_loss", f64::NAN)])
            .unwrap();
        let bytes = std::fs::read(writer.path()).unwrap();
        let mut events = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            let header_crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
            assert_eq!(header_crc, masked_crc(&bytes[at..at + 8]));
            let record = &bytes[at + 12..at + 12 + len];
            let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
            assert_eq!(crc, masked_crc(record));
            events.push(Event::decode(record).unwrap());
            at += 16 + len;
        }
        assert_eq!(events.len(), 3);
        assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
        assert_eq!(
            (events[1].step, events[1].session_log.as_ref().map(|s| s.status)),
            (200, Some(1))
        );
        let summary = events[2].summary.as_ref().unwrap();
        assert_eq!(events[2].step, 300);
        assert_eq!(summary.value.len(), 1, "the NaN is left out");
        assert_eq!(summary.value[0].tag, "eval_return");
        assert_eq!(summary.value[0].simple_value, Some(-150.5));
    }
}
