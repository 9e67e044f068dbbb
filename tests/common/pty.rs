//! A program on a real pseudo-terminal, for what only a terminal shows: the
//! interactive REPL (its line editor, when its answers reach the screen).
//! Made with `openpty(3)`; the child gets the terminal as its controlling
//! one, as a shell would give it.

use std::io::{Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Pty {
    master: std::fs::File,
    child: Child,
    /// Everything the program wrote so far.
    pub seen: String,
    /// Where the next `expect` starts looking in `seen`.
    cursor: usize,
}

impl Pty {
    /// Starts `program` with `args` and `env` on a new terminal of 120 x 40.
    pub fn spawn(program: &Path, args: &[&str], env: &[(&str, &str)], dir: &Path) -> Pty {
        let (mut master, mut slave) = (0, 0);
        let size = libc::winsize {
            ws_row: 40,
            ws_col: 120,
            ws_xpixel: 0,
            ws_ypixel: 0,
        };
        // SAFETY: openpty writes two descriptors into the given integers;
        // the name and attributes are optional and passed as null.
        let made = unsafe { libc::openpty(&mut master, &mut slave, std::ptr::null_mut(), std::ptr::null(), &size) };
        assert_eq!(made, 0, "openpty: {}", std::io::Error::last_os_error());
        // Close-on-exec, so that programs other tests start meanwhile do not
        // inherit the terminal and keep it open after this one ends.
        for fd in [master, slave] {
            // SAFETY: fcntl on descriptors just opened here.
            unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) };
        }
        // SAFETY: both descriptors were just opened and are owned here alone.
        let (master, slave) = unsafe { (std::fs::File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        let mut command = Command::new(program);
        command
            .args(args)
            .current_dir(dir)
            .env("TERM", "xterm")
            .stdin(Stdio::from(slave.try_clone().unwrap()))
            .stdout(Stdio::from(slave.try_clone().unwrap()))
            .stderr(Stdio::from(slave));
        for (key, value) in env {
            command.env(key, value);
        }
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            command.pre_exec(|| {
                if libc::setsid() < 0 || libc::ioctl(0, libc::TIOCSCTTY, 0) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = command.spawn().unwrap();
        // The command (and with it the parent's copies of the terminal's
        // side) is dropped here, so the master reads end when the child does.
        drop(command);
        Pty {
            master,
            child,
            seen: String::new(),
            cursor: 0,
        }
    }

    /// Types `text` (a line ends with "\r", as the Enter key sends it).
    pub fn send(&mut self, text: &str) {
        self.master.write_all(text.as_bytes()).unwrap();
        self.master.flush().unwrap();
    }

    /// Reads until `text` appears after what earlier calls matched, and
    /// returns what came before it; panics with everything seen after
    /// `timeout`.
    pub fn expect(&mut self, text: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(at) = self.seen[self.cursor..].find(text) {
                let before = self.seen[self.cursor..self.cursor + at].to_string();
                self.cursor += at + text.len();
                return before;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            assert!(
                !left.is_zero() && self.read_some(left),
                "`{text}` did not appear within {timeout:?}; the terminal showed:\n{}",
                self.seen
            );
        }
    }

    /// Waits up to `timeout` for output; false at the end of it or of the
    /// program.
    fn read_some(&mut self, timeout: Duration) -> bool {
        let mut poll = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let millis = timeout.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd.
        let ready = unsafe { libc::poll(&mut poll, 1, millis) };
        if ready <= 0 {
            return false;
        }
        let mut buffer = [0u8; 4096];
        match self.master.read(&mut buffer) {
            // Linux answers EIO once the terminal's last other side closed.
            Ok(0) | Err(_) => false,
            Ok(n) => {
                self.seen.push_str(&String::from_utf8_lossy(&buffer[..n]));
                true
            }
        }
    }

    /// Waits for the program to end and returns its status.
    pub fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            // Drain the output so the program never blocks on a full terminal.
            while self.read_some(Duration::from_millis(10)) {}
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("the program did not end within {timeout:?}; it showed:\n{}", self.seen);
            }
        }
    }
}

impl Drop for Pty {
    /// A test that fails midway leaves no program behind.
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Pty {
    /// Closes the terminal as a closed window or a dropped ssh connection
    /// does, and waits up to `timeout` for the program to end: its status,
    /// or `None` if it is still running (it is then killed).
    pub fn hang_up(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        // Replacing the master closes it: the terminal hangs up.
        self.master = std::fs::File::open("/dev/null").unwrap();
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Pty {
    /// Sends `signal` to the program (as `kill` would).
    pub fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on the child's pid.
        unsafe { libc::kill(self.child.id() as i32, signal) };
    }

    /// Waits up to `timeout` for the program to end, without closing the
    /// terminal.
    pub fn ended_within(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            while self.read_some(Duration::from_millis(10)) {}
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
        }
        None
    }
}
