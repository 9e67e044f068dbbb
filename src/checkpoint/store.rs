//! How a checkpoint reaches the disk, so that a crash at any point, and a
//! second crash while recovering from the first, leaves a whole checkpoint
//! at most one save old.
//!
//! A checkpoint `NAME` is a folder. Beside it two more may exist:
//! `NAME.tmp` (the next checkpoint, being written) and `NAME.old` (the one
//! being replaced). A folder is **complete** when its `meta.ron` exists and
//! every file that `meta.ron` lists is there with the size it lists (a
//! `meta.ron` that does not parse counts as complete, so that reading it
//! reports the damage). `meta.ron` is the last file written into a folder
//! and the first removed from a folder being deleted, so a folder without
//! it is never read, whatever else it holds.
//!
//! **Saving** (the numbers are the crash points of [`CrashPoint`]):
//!
//! 1. Recover (below); remove an (incomplete) `NAME.tmp` left over. [1]
//! 2. Create `NAME.tmp`; the learner writes its files into it. [2]
//! 3. Sync every file, and record its size and CRC-32 in the meta. [3]
//! 4. Write `meta.ron.part`, sync it, rename it to `meta.ron`, sync the
//!    folder. [4, 5] `NAME.tmp` is now complete: the new checkpoint exists.
//! 5. Promote `NAME.tmp`: retire a `NAME.old` left over; rename `NAME` to
//!    `NAME.old` and sync the parent [6]; rename `NAME.tmp` to `NAME` and
//!    sync the parent [7]; retire `NAME.old` [8, 9].
//!
//! **Retiring** a folder removes its `meta.ron` and syncs the folder [8],
//! then removes the rest [9]: interrupted, it leaves a folder without
//! `meta.ron`, which nothing reads and the next save removes.
//!
//! **Reading** ([`resolve`]) takes the first complete folder of `NAME.tmp`,
//! `NAME`, `NAME.old`. That is the newest: a complete `NAME.tmp` is newer
//! than `NAME`, because every save recovers before it writes, so no
//! complete `NAME.tmp` survives into the next save; and `NAME` is newer
//! than `NAME.old`.
//!
//! **Recovering** brings the three folders back to one: when `NAME.tmp` is
//! complete it is promoted (step 5); otherwise, when `NAME` is complete,
//! `NAME.tmp` and `NAME.old` are retired; otherwise, when `NAME.old` is
//! complete, an incomplete `NAME` is retired and `NAME.old` renamed to
//! `NAME`. Nothing complete is removed before a newer complete folder is in
//! place, so recovery can itself be interrupted anywhere.
//!
//! Directory syncs are best effort (some file systems refuse them); file
//! syncs are not. Checksums are checked when a checkpoint's files are read
//! for use ([`verify`]), not when checkpoints are listed.
//!
//! **Crash injection**: the environment variable `DELAYLAB_CRASH_AT=P` (or
//! `P@K`, the K-th time point P is reached) aborts the process at point P
//! of a save, as a power cut or `kill -9` would stop it; tests in the same
//! process stop a save at a point instead ([`stop_saves_at`]), leaving the
//! files as the crash would.

use std::cell::Cell;
use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use super::{CheckpointError, CheckpointMeta, META_FILE};

/// A file of a checkpoint as `meta.ron` records it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileSum {
    pub name: String,
    pub bytes: u64,
    /// CRC-32 (IEEE) of the file's bytes.
    pub crc32: u32,
}

/// The numbered points of a save (the module header), where the
/// crash-injection tests stop it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(usize)]
pub enum CrashPoint {
    /// A leftover `NAME.tmp` is removed; nothing new is written yet.
    TmpCleared = 1,
    /// The learner's files are in `NAME.tmp`, not yet synced.
    FilesWritten = 2,
    /// They are synced and summed.
    FilesSynced = 3,
    /// `meta.ron.part` is written and synced.
    MetaWritten = 4,
    /// `meta.ron` is in place: `NAME.tmp` is complete.
    TmpComplete = 5,
    /// `NAME` has become `NAME.old`.
    OldMoved = 6,
    /// `NAME.tmp` has become `NAME`.
    NewInPlace = 7,
    /// A retired folder has lost its `meta.ron`.
    RetireMeta = 8,
    /// A retired folder is gone.
    Retired = 9,
}

/// How many crash points a save has (numbered from 1).
pub const CRASH_POINTS: usize = 9;

/// The environment variable that aborts the process at a crash point.
pub const CRASH_VARIABLE: &str = "DELAYLAB_CRASH_AT";

thread_local! {
    static STOP_AT: Cell<Option<usize>> = const { Cell::new(None) };
}

/// Makes this thread's next saves stop (with [`CheckpointError::Interrupted`])
/// when they reach point `point`, leaving the files as a crash there would
/// (`None`: run to the end). For the crash-injection tests.
#[doc(hidden)]
pub fn stop_saves_at(point: Option<usize>) {
    STOP_AT.with(|p| p.set(point));
}

/// `DELAYLAB_CRASH_AT` as (point, occurrence).
fn crash_setting() -> Option<(usize, usize)> {
    static SETTING: OnceLock<Option<(usize, usize)>> = OnceLock::new();
    *SETTING.get_or_init(|| {
        let text = std::env::var(CRASH_VARIABLE).ok()?;
        let (point, nth) = text.split_once('@').unwrap_or((&text, "1"));
        Some((point.trim().parse().ok()?, nth.trim().parse().ok()?))
    })
}

fn reached(point: CrashPoint) -> Result<(), CheckpointError> {
    let n = point as usize;
    if STOP_AT.with(Cell::get) == Some(n) {
        return Err(CheckpointError::Interrupted { point: n });
    }
    if let Some((at, nth)) = crash_setting()
        && at == n
    {
        static SEEN: AtomicUsize = AtomicUsize::new(0);
        if SEEN.fetch_add(1, Ordering::SeqCst) + 1 == nth {
            eprintln!("{CRASH_VARIABLE}={at}@{nth}: aborting at save point {at}");
            std::process::abort();
        }
    }
    Ok(())
}

fn io_error(path: &Path) -> impl FnOnce(io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// `dir` with `suffix` added to its name.
pub(crate) fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let mut name = dir.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(suffix);
    dir.with_file_name(name)
}

/// Syncs a directory's entries (best effort: some file systems refuse).
fn sync_dir(dir: &Path) {
    if let Ok(file) = File::open(dir) {
        let _ = file.sync_all();
    }
}

fn parent_of(dir: &Path) -> PathBuf {
    match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The files `meta.ron` at `dir` lists, or `None` when it does not parse.
fn listed_files(dir: &Path) -> Option<Vec<FileSum>> {
    let text = crate::input::read_regular(&dir.join(META_FILE), super::MAX_META_BYTES).ok()?;
    let meta: CheckpointMeta = ron::from_str(&text).ok()?;
    Some(meta.files)
}

/// Whether the folder `dir` is a complete checkpoint (the module header).
pub fn is_complete(dir: &Path) -> bool {
    if !dir.join(META_FILE).is_file() {
        return false;
    }
    match listed_files(dir) {
        None => true,
        Some(files) => files.iter().all(|f| {
            fs::metadata(dir.join(&f.name))
                .map(|m| m.is_file() && m.len() == f.bytes)
                .unwrap_or(false)
        }),
    }
}

/// The folder holding the newest complete checkpoint of `dir`: `dir.tmp`,
/// `dir` or `dir.old` (the module header).
pub fn resolve(dir: &Path) -> Result<PathBuf, CheckpointError> {
    let candidates = [sibling(dir, ".tmp"), dir.to_path_buf(), sibling(dir, ".old")];
    if let Some(found) = candidates.iter().find(|candidate| is_complete(candidate)) {
        return Ok(found.clone());
    }
    // `dir` itself with its meta.ron but a file missing or cut short: say
    // which, rather than that nothing is there.
    if let Some(problem) = incompleteness(dir) {
        return Err(CheckpointError::Corrupt {
            path: dir.to_path_buf(),
            message: problem,
        });
    }
    // A meta.ron that is there but cannot be read (a FIFO, a device, too
    // large, not text, not a checkpoint's) is that, not a missing one.
    let meta = dir.join(META_FILE);
    if meta.symlink_metadata().is_ok() {
        let message = match crate::input::read_regular(&meta, super::MAX_META_BYTES) {
            Err(e) => format!("{META_FILE}: {e}"),
            Ok(text) => match ron::from_str::<CheckpointMeta>(&text) {
                Err(e) => format!("{META_FILE}:{}:{}: {}", e.span.start.line, e.span.start.col, e.code),
                Ok(_) => format!("{META_FILE} is there, but the checkpoint is not complete"),
            },
        };
        return Err(CheckpointError::Corrupt {
            path: dir.to_path_buf(),
            message,
        });
    }
    Err(CheckpointError::Missing {
        path: dir.to_path_buf(),
    })
}

/// What keeps the folder `dir`, whose `meta.ron` lists its files, from
/// being complete (`None` when it is, or has no readable `meta.ron`).
fn incompleteness(dir: &Path) -> Option<String> {
    let files = listed_files(dir)?;
    files.iter().find_map(|f| match fs::metadata(dir.join(&f.name)) {
        Ok(m) if m.is_file() && m.len() == f.bytes => None,
        Ok(m) => Some(format!(
            "{} is {} bytes, but {META_FILE} recorded {}: the file was damaged, or replaced by another",
            f.name,
            m.len(),
            f.bytes
        )),
        Err(_) => Some(format!("{} is missing, though {META_FILE} lists it", f.name)),
    })
}

/// Removes the folder `dir`, `meta.ron` first (the module header).
fn retire(dir: &Path) -> Result<(), CheckpointError> {
    if !dir.exists() {
        return Ok(());
    }
    let meta = dir.join(META_FILE);
    if meta.exists() {
        fs::remove_file(&meta).map_err(io_error(&meta))?;
        sync_dir(dir);
    }
    reached(CrashPoint::RetireMeta)?;
    fs::remove_dir_all(dir).map_err(io_error(dir))?;
    sync_dir(&parent_of(dir));
    reached(CrashPoint::Retired)
}

/// Puts the complete `dir.tmp` in the place of `dir` (step 5).
fn promote(dir: &Path) -> Result<(), CheckpointError> {
    let (tmp, old, parent) = (sibling(dir, ".tmp"), sibling(dir, ".old"), parent_of(dir));
    retire(&old)?;
    if dir.exists() {
        fs::rename(dir, &old).map_err(io_error(dir))?;
        sync_dir(&parent);
        reached(CrashPoint::OldMoved)?;
    }
    fs::rename(&tmp, dir).map_err(io_error(dir))?;
    sync_dir(&parent);
    reached(CrashPoint::NewInPlace)?;
    retire(&old)
}

/// Brings `dir`, `dir.tmp` and `dir.old` back to one checkpoint at `dir`,
/// the newest complete one, or to none when none is complete (the module
/// header). Run before every save; safe to interrupt anywhere.
pub fn recover(dir: &Path) -> Result<(), CheckpointError> {
    let (tmp, old) = (sibling(dir, ".tmp"), sibling(dir, ".old"));
    if is_complete(&tmp) {
        return promote(dir);
    }
    if !is_complete(dir) && is_complete(&old) {
        retire(dir)?;
        fs::rename(&old, dir).map_err(io_error(&old))?;
        sync_dir(&parent_of(dir));
    }
    retire(&old)?;
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(io_error(&tmp))?;
    }
    Ok(())
}

/// Reads `path` through, giving its size and CRC-32.
fn sum_file(path: &Path) -> Result<(u64, u32), CheckpointError> {
    let mut file = File::open(path).map_err(io_error(path))?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = file.read(&mut buf).map_err(io_error(path))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        bytes += n as u64;
    }
    Ok((bytes, hasher.finalize()))
}

/// Syncs and sums the files the learner wrote into `tmp`, by name.
fn seal_files(tmp: &Path) -> Result<Vec<FileSum>, CheckpointError> {
    let mut names = Vec::new();
    for entry in fs::read_dir(tmp).map_err(io_error(tmp))? {
        let entry = entry.map_err(io_error(tmp))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.file_type().map_err(io_error(tmp))?.is_file() && name != META_FILE {
            names.push(name);
        }
    }
    names.sort();
    names
        .into_iter()
        .map(|name| {
            let path = tmp.join(&name);
            File::open(&path).and_then(|f| f.sync_all()).map_err(io_error(&path))?;
            let (bytes, crc32) = sum_file(&path)?;
            Ok(FileSum { name, bytes, crc32 })
        })
        .collect()
}

/// Writes a checkpoint to `dir`, replacing any checkpoint there (the
/// module header): `write` puts the learner's files into the folder it is
/// given and says whether they hold its experience; `meta.ron`, with the
/// files' sizes and checksums, follows.
pub fn save(
    dir: &Path,
    meta: &CheckpointMeta,
    write: impl FnOnce(&Path) -> Result<bool, CheckpointError>,
) -> Result<(), CheckpointError> {
    recover(dir)?;
    let tmp = sibling(dir, ".tmp");
    reached(CrashPoint::TmpCleared)?;
    fs::create_dir_all(&tmp).map_err(io_error(&tmp))?;
    let has_replay = write(&tmp)?;
    reached(CrashPoint::FilesWritten)?;
    let files = seal_files(&tmp)?;
    reached(CrashPoint::FilesSynced)?;
    let meta = CheckpointMeta {
        has_replay,
        files,
        ..meta.clone()
    };
    let part = write_meta_part(&tmp, &meta)?;
    reached(CrashPoint::MetaWritten)?;
    install_meta(&tmp, &part)?;
    reached(CrashPoint::TmpComplete)?;
    promote(dir)
}

/// Writes `meta` into `folder` as `meta.ron.part`, synced; returns its path.
fn write_meta_part(folder: &Path, meta: &CheckpointMeta) -> Result<PathBuf, CheckpointError> {
    let text =
        ron::ser::to_string_pretty(meta, ron::ser::PrettyConfig::default()).map_err(|e| CheckpointError::Meta {
            path: folder.join(META_FILE),
            message: e.to_string(),
        })?;
    let part = folder.join(format!("{META_FILE}.part"));
    let mut file = File::create(&part).map_err(io_error(&part))?;
    file.write_all(text.as_bytes()).map_err(io_error(&part))?;
    file.sync_all().map_err(io_error(&part))?;
    Ok(part)
}

/// Renames the written `part` over `folder`'s `meta.ron` (one atomic step)
/// and syncs the folder.
fn install_meta(folder: &Path, part: &Path) -> Result<(), CheckpointError> {
    let meta_path = folder.join(META_FILE);
    fs::rename(part, &meta_path).map_err(io_error(&meta_path))?;
    sync_dir(folder);
    Ok(())
}

/// What [`keep_only`] kept and removed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Slimmed {
    /// The files the checkpoint still lists, by name.
    pub kept: Vec<String>,
    /// The files removed, by name.
    pub removed: Vec<String>,
    /// Their bytes.
    pub freed: u64,
}

/// Leaves the checkpoint at `dir` (recovered first) holding only the files
/// it lists that are named in `keep`, and `meta.ron`, which then lists only
/// them; a checkpoint that lost any file no longer claims its experience
/// (`has_replay`). For finished runs, which train no more: the caller
/// checks that. The folder is complete at every point: the new `meta.ron`
/// replaces the old in one rename before any file goes, and every other
/// file in the folder (those no longer listed, left by a call that was
/// interrupted) is then removed, so calling it again finishes the job.
pub fn keep_only(dir: &Path, keep: &[&str]) -> Result<Slimmed, CheckpointError> {
    // After recovery `dir` is the only candidate left, so reading it fails
    // unless it is complete.
    recover(dir)?;
    let meta = super::read_meta(dir)?;
    let files: Vec<FileSum> = meta
        .files
        .iter()
        .filter(|f| keep.contains(&f.name.as_str()))
        .cloned()
        .collect();
    if files.len() < meta.files.len() {
        let slim = CheckpointMeta {
            has_replay: false,
            files: files.clone(),
            ..meta
        };
        let part = write_meta_part(dir, &slim)?;
        install_meta(dir, &part)?;
    }
    let kept: Vec<String> = files.into_iter().map(|f| f.name).collect();
    let mut slimmed = Slimmed {
        kept,
        ..Slimmed::default()
    };
    let mut entries: Vec<(String, PathBuf)> = Vec::new();
    for entry in fs::read_dir(dir).map_err(io_error(dir))? {
        let entry = entry.map_err(io_error(dir))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.file_type().map_err(io_error(dir))?.is_file() && name != META_FILE && !slimmed.kept.contains(&name) {
            entries.push((name, entry.path()));
        }
    }
    entries.sort();
    for (name, path) in entries {
        slimmed.freed += fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        fs::remove_file(&path).map_err(io_error(&path))?;
        slimmed.removed.push(name);
    }
    sync_dir(dir);
    Ok(slimmed)
}

/// Checks the files named `names` (all that `meta` lists when `None`) of
/// the checkpoint folder `dir` against the sizes and checksums in `meta`:
/// a file changed, damaged or swapped for another since the checkpoint
/// was written is refused, naming it.
pub fn verify(dir: &Path, meta: &CheckpointMeta, names: Option<&[&str]>) -> Result<(), CheckpointError> {
    for file in &meta.files {
        if names.is_some_and(|names| !names.contains(&file.name.as_str())) {
            continue;
        }
        let path = dir.join(&file.name);
        let (bytes, crc32) = sum_file(&path)?;
        if (bytes, crc32) != (file.bytes, file.crc32) {
            return Err(CheckpointError::Corrupt {
                path,
                message: format!(
                    "{bytes} bytes with CRC-32 {crc32:08x}, but {META_FILE} recorded {} bytes with {:08x}: \
                     the file was damaged, or replaced by another, after the checkpoint was written",
                    file.bytes, file.crc32
                ),
            });
        }
    }
    Ok(())
}
