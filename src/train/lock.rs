//! One process per run folder: a run's trainer holds an exclusive
//! `flock(2)` on `RUN/.lock` from before it creates or truncates anything
//! in the folder until it ends. The kernel releases the lock when the
//! process dies, however it dies, so a crashed worker never blocks its run:
//! the next process takes the lock and resumes. The file holds the holder's
//! host and pid, for the message a second process gets.
//!
//! On NFS, `flock` is emulated with POSIX byte-range locks by Linux clients
//! (since 2.6.12) and then works between machines when the server runs the
//! lock manager (NFSv4, or NFSv3 with lockd); without one the lock holds
//! only between processes of one machine. A lock held by a machine that
//! crashed is released when the server notices (NFSv4's lease, about 90 s).

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// The lock file's name inside a run folder.
pub const LOCK_FILE: &str = ".lock";

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{}: the run is in use by {holder}; wait for it to end, or stop it (it saves a checkpoint)", dir.display())]
    Held { dir: PathBuf, holder: String },
    #[error("{}: cannot lock the run folder: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
}

/// The lock on a run folder, released when dropped (or when the process
/// ends).
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    dir: PathBuf,
}

impl RunLock {
    /// Takes the lock on the run folder `dir`, creating the folder if
    /// needed; fails at once, naming the holder, when another process
    /// holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        // Never through a link (the holder is written into the file): a
        // `.lock` that links elsewhere once had its target replaced.
        if std::fs::symlink_metadata(&path).is_ok_and(|m| !m.is_file()) {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "is not a regular file (a link, a FIFO, a folder): delaylab writes only its own files in a run folder",
            )));
        }
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        if let Err(error) = lock_exclusively(&file) {
            if error.kind() != std::io::ErrorKind::WouldBlock {
                return Err(io(error));
            }
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            let holder = if holder.is_empty() {
                "another process".to_string()
            } else {
                holder.chars().take(200).collect()
            };
            return Err(LockError::Held {
                dir: dir.to_path_buf(),
                holder,
            });
        }
        let me = format!("process {} on host {}\n", std::process::id(), host_name());
        file.set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| file.write_all(me.as_bytes()))
            .map_err(io)?;
        Ok(RunLock {
            _file: file,
            dir: dir.to_path_buf(),
        })
    }

    /// The locked run folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

/// Tries for an exclusive lock on `file` for a moment: `study --status`
/// probes locks with a shared one held for microseconds, which must not
/// turn a trainer away.
fn lock_exclusively(file: &File) -> std::io::Result<()> {
    for attempt in 0..5 {
        // SAFETY: flock(2) on a descriptor the caller owns.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            return Ok(());
        }
        let error = std::io::Error::last_os_error();
        if error.kind() != std::io::ErrorKind::WouldBlock || attempt == 4 {
            return Err(error);
        }
        std::thread::sleep(std::time::Duration::from_millis(40));
    }
    unreachable!("the last attempt returns")
}

/// Who holds the lock on the run folder `dir` ("process P on host H"),
/// and since when (the lock file's age); `None` when nobody does. Creates
/// nothing.
pub fn holder(dir: &Path) -> Option<(String, std::time::Duration)> {
    let path = dir.join(LOCK_FILE);
    let mut file = File::open(&path).ok()?;
    // A shared lock fails only against a holder's exclusive one.
    // SAFETY: flock(2) on a descriptor this function owns; closing it
    // releases the lock.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_SH | libc::LOCK_NB) } == 0 {
        return None;
    }
    let mut text = String::new();
    let _ = file.read_to_string(&mut text);
    let age = file
        .metadata()
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .unwrap_or_default();
    let text = text.trim();
    let who = if text.is_empty() { "another process" } else { text };
    Some((who.chars().take(200).collect(), age))
}

/// This machine's name (gethostname(2)), or "unknown".
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    match std::str::from_utf8(&buf[..end]) {
        Ok(name) if ok && !name.is_empty() => name.to_string(),
        _ => "unknown".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_with_the_first_ones_name_until_it_lets_go() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        let first = RunLock::acquire(&dir).unwrap();
        // flock locks belong to open files: a second open in this process
        // conflicts as another process would.
        let err = RunLock::acquire(&dir).unwrap_err().to_string();
        assert!(
            err.contains(&format!("process {}", std::process::id())) && err.contains(&host_name()),
            "{err}"
        );
        assert!(err.contains("in use by"), "{err}");
        let (who, _) = holder(&dir).expect("held");
        assert!(who.contains(&format!("process {}", std::process::id())), "{who}");
        drop(first);
        assert!(holder(&dir).is_none());
        let again = RunLock::acquire(&dir).unwrap();
        assert_eq!(again.dir(), dir);
    }
}
