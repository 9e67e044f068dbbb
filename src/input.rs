//! Reading user files (action sequences, initial states) with errors that
//! say where the problem is: file, line and column.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

use crate::env::PhysicsState;

/// A problem in a user's file, with its place.
#[derive(Debug, thiserror::Error)]
pub struct InputError {
    pub path: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// 1-based column, when known.
    pub column: Option<usize>,
    pub message: String,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.column {
                write!(f, ":{column}")?;
            }
        }
        write!(f, ": {}", self.message)
    }
}

impl InputError {
    fn at(path: &Path, line: Option<usize>, column: Option<usize>, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            line,
            column,
            message: message.into(),
        }
    }
}

/// The largest action or state file read (millions of steps' actions).
pub const MAX_INPUT_BYTES: u64 = 256 << 20;

fn read_text(path: &Path) -> Result<String, InputError> {
    read_regular(path, MAX_INPUT_BYTES).map_err(|e| InputError::at(path, None, None, format!("cannot read: {e}")))
}

/// Reads a regular file of at most `cap` bytes as text. Anything else is
/// refused before a byte is read: a FIFO (which would block), a device
/// (`/dev/zero` never ends), a folder, or a file over the cap. Links are
/// followed to what they name, which must itself be a regular file. Every
/// file delaylab reads from a run folder or a flag goes through here, since
/// those come from other machines, copies and old versions.
pub fn read_regular(path: &Path, cap: u64) -> std::io::Result<String> {
    use std::io::{Error, ErrorKind, Read};
    let refuse = |kind: ErrorKind, message: String| Err(Error::new(kind, message));
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return refuse(ErrorKind::InvalidInput, not_regular(&meta));
    }
    if meta.len() > cap {
        return refuse(
            ErrorKind::InvalidData,
            format!("it is {} bytes, more than the {cap} such a file may have", meta.len()),
        );
    }
    // Opened without blocking, and checked again once open: what the name
    // pointed to may have been swapped for a FIFO in between.
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path)?;
    let open_meta = file.metadata()?;
    if !open_meta.is_file() {
        return refuse(ErrorKind::InvalidInput, not_regular(&open_meta));
    }
    let mut bytes = Vec::new();
    file.take(cap + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > cap {
        return refuse(
            ErrorKind::InvalidData,
            format!("it grew past the {cap} bytes such a file may have"),
        );
    }
    String::from_utf8(bytes).map_err(|e| Error::new(ErrorKind::InvalidData, format!("not UTF-8 text: {e}")))
}

/// Every directory under `roots` (the roots included), each real directory
/// once however many links lead to it, in path order; `descend` says
/// whether to look inside a directory (by its path). A link that makes a
/// loop (`ln -s .. runs/a/loop`) is seen once and left: a report once
/// counted one run 41 times through one.
pub fn walk_dirs(roots: &[PathBuf], descend: impl Fn(&Path) -> bool) -> Vec<PathBuf> {
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    let mut stack: Vec<PathBuf> = roots.iter().rev().cloned().collect();
    while let Some(dir) = stack.pop() {
        let Ok(meta) = std::fs::metadata(&dir) else {
            continue;
        };
        if !meta.is_dir() || !seen.insert(identity(&meta, &dir)) {
            continue;
        }
        out.push(dir.clone());
        if !descend(&dir) {
            continue;
        }
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut children: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        children.sort();
        stack.extend(children.into_iter().rev());
    }
    out
}

/// What names a directory whatever the path: its device and inode.
fn identity(meta: &std::fs::Metadata, path: &Path) -> (u64, u64, PathBuf) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let _ = path;
        (meta.dev(), meta.ino(), PathBuf::new())
    }
    #[cfg(not(unix))]
    {
        let _ = meta;
        (0, 0, path.canonicalize().unwrap_or_else(|_| path.to_path_buf()))
    }
}

/// Whether `path` is a regular file whose text begins with `prefix`: only
/// the prefix's bytes are read (a folder is recognised as delaylab's by the
/// first line of a file that may be large).
pub fn starts_with(path: &Path, prefix: &str) -> bool {
    use std::io::Read;
    let Ok(file) = std::fs::File::open(path) else {
        return false;
    };
    if !file.metadata().is_ok_and(|m| m.is_file()) {
        return false;
    }
    let mut head = Vec::with_capacity(prefix.len());
    file.take(prefix.len() as u64).read_to_end(&mut head).is_ok() && head == prefix.as_bytes()
}

fn not_regular(meta: &std::fs::Metadata) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let kind = meta.file_type();
        if kind.is_fifo() {
            return "not a regular file but a FIFO (reading it would wait for a writer)".into();
        }
        if kind.is_char_device() || kind.is_block_device() {
            return "not a regular file but a device".into();
        }
        if kind.is_socket() {
            return "not a regular file but a socket".into();
        }
    }
    if meta.is_dir() {
        "not a regular file but a folder".into()
    } else {
        "not a regular file".into()
    }
}

/// serde_json's message without its own " at line L column C" suffix,
/// which [`InputError`] states in front.
fn json_message(error: &serde_json::Error) -> String {
    let text = error.to_string();
    match text.rfind(" at line ") {
        Some(at) => text[..at].to_string(),
        None => text,
    }
}

/// Parses JSON text; `line_offset` places it in a larger file.
fn parse_json<T: DeserializeOwned>(path: &Path, text: &str, line_offset: usize, what: &str) -> Result<T, InputError> {
    serde_json::from_str(text).map_err(|e| {
        let mut message = format!("{}: expected {what}", json_message(&e));
        if ["NaN", "nan", "Infinity", "inf"].iter().any(|t| text.contains(t)) {
            message.push_str(" (NaN and infinities are not allowed: actions and states must be finite)");
        }
        InputError::at(path, Some(line_offset + e.line()), Some(e.column().max(1)), message)
    })
}

/// Reads an action sequence: JSON Lines, one JSON array of numbers per
/// line, one action per control step. Blank lines are skipped. Every action
/// must have `action_dim` finite components.
pub fn read_actions(path: &Path, action_dim: usize) -> Result<Vec<Vec<f64>>, InputError> {
    let text = read_text(path)?;
    let mut actions = Vec::new();
    for (index, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let what = format!("a JSON array of {action_dim} numbers");
        let action: Vec<f64> = parse_json(path, line, index, &what)?;
        if action.len() != action_dim {
            return Err(InputError::at(
                path,
                Some(index + 1),
                None,
                format!("action has {} components, the task expects {action_dim}", action.len()),
            ));
        }
        if let Some(i) = action.iter().position(|a| !a.is_finite()) {
            return Err(InputError::at(
                path,
                Some(index + 1),
                None,
                format!("action component {i} is {}: actions must be finite", action[i]),
            ));
        }
        actions.push(action);
    }
    if actions.is_empty() {
        return Err(InputError::at(
            path,
            None,
            None,
            "no actions: expected one JSON array per line",
        ));
    }
    Ok(actions)
}

/// Reads an initial state: JSON `{"qpos": [...], "qvel": [...]}`.
pub fn read_physics_state(path: &Path) -> Result<PhysicsState, InputError> {
    let text = read_text(path)?;
    parse_json(path, &text, 0, r#"an object {"qpos": [numbers], "qvel": [numbers]}"#)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_directory_is_walked_once_whatever_links_lead_to_it() {
        let tmp = tempfile::tempdir().unwrap();
        let runs = tmp.path().join("runs");
        std::fs::create_dir_all(runs.join("a/b")).unwrap();
        std::os::unix::fs::symlink("..", runs.join("a/loop")).unwrap();
        std::os::unix::fs::symlink("../a", runs.join("a/b/up")).unwrap();
        let dirs = walk_dirs(std::slice::from_ref(&runs), |_| true);
        let names: Vec<String> = dirs
            .iter()
            .map(|d| d.strip_prefix(tmp.path()).unwrap().display().to_string())
            .collect();
        assert_eq!(names, ["runs", "runs/a", "runs/a/b"]);
    }

    #[test]
    fn only_regular_files_under_their_cap_are_read() {
        let tmp = tempfile::tempdir().unwrap();
        let file = tmp.path().join("a.txt");
        std::fs::write(&file, "hello").unwrap();
        assert_eq!(read_regular(&file, 5).unwrap(), "hello");
        let e = read_regular(&file, 4).unwrap_err().to_string();
        assert!(e.contains("5 bytes, more than the 4"), "{e}");
        let e = read_regular(Path::new("/dev/zero"), 1 << 20).unwrap_err().to_string();
        assert!(e.contains("device"), "{e}");
        let link = tmp.path().join("zero");
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        assert!(read_regular(&link, 1 << 20).unwrap_err().to_string().contains("device"));
        let fifo = tmp.path().join("fifo");
        let name = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo with a valid path.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
        assert!(read_regular(&fifo, 1 << 20).unwrap_err().to_string().contains("FIFO"));
        assert!(
            read_regular(tmp.path(), 1 << 20)
                .unwrap_err()
                .to_string()
                .contains("folder")
        );
    }
    use std::io::Write;

    fn file(content: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(content.as_bytes()).unwrap();
        f
    }

    #[test]
    fn actions_are_read_line_by_line() {
        let f = file("[0.5, -1]\n\n[1e-3, 2]\n");
        let actions = read_actions(f.path(), 2).unwrap();
        assert_eq!(actions, vec![vec![0.5, -1.0], vec![1e-3, 2.0]]);
    }

    #[test]
    fn a_malformed_line_is_named() {
        let f = file("[0.5, -1]\n[0.1, oops]\n");
        let err = read_actions(f.path(), 2).unwrap_err();
        assert_eq!((err.line, err.column.is_some()), (Some(2), true));
        assert!(err.to_string().contains(":2:"), "{err}");
        assert!(err.message.contains("expected a JSON array of 2 numbers"), "{err}");
    }

    #[test]
    fn wrong_length_and_non_finite_actions_are_refused() {
        let f = file("[0.5, -1]\n[0.1]\n");
        let err = read_actions(f.path(), 2).unwrap_err();
        assert_eq!(err.line, Some(2));
        assert!(err.message.contains("1 components, the task expects 2"), "{err}");
        let f = file("[NaN, 1]\n");
        let err = read_actions(f.path(), 2).unwrap_err();
        assert_eq!(err.line, Some(1));
        assert!(err.message.contains("must be finite"), "{err}");
        let f = file("[1e400, 1]\n");
        assert!(read_actions(f.path(), 2).is_err());
        let f = file("\n\n");
        assert!(read_actions(f.path(), 2).unwrap_err().message.contains("no actions"));
    }

    #[test]
    fn states_need_exactly_qpos_and_qvel() {
        let f = file("{\"qpos\": [1, 2],\n \"qvel\": [3]}");
        let state = read_physics_state(f.path()).unwrap();
        assert_eq!(state.qpos, vec![1.0, 2.0]);
        let f = file("{\"qpos\": [1, 2],\n \"qvl\": [3]}");
        let err = read_physics_state(f.path()).unwrap_err();
        assert_eq!(err.line, Some(2));
        assert!(err.message.contains("unknown field `qvl`"), "{err}");
        let missing = read_physics_state(Path::new("/nonexistent/state.json")).unwrap_err();
        assert!(missing.to_string().contains("cannot read"), "{missing}");
    }
}
