//! `delaylab` with no arguments: the interactive screen (ratatui over
//! crossterm). The workspace runs on a worker thread ([`Worker`]); this
//! thread reads keys, sends commands, takes in reports and draws, about
//! 30 times a second. The terminal is restored once, by this thread: on
//! quit, on error, on a panic here (ratatui's hook), and after the worker
//! reports a panic on its own thread (shown, then the screen ends with an
//! error). SIGTERM and SIGHUP (and SIGINT from `kill`) quit as `q` does,
//! stopping the sessions with checkpoints; a second one quits at once.

pub mod app;
mod confirm;
pub mod picture;
pub mod theme;
pub mod view;

use std::io::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use ratatui::crossterm::event::{self, Event};

use crate::command::Command;
use crate::model::device::DeviceKind;
use crate::session::SessionError;
use crate::session::worker::Worker;
pub use app::{App, Places, Tab};

/// The frame period: 30 frames per second.
const FRAME: Duration = Duration::from_millis(33);

#[derive(Debug, thiserror::Error)]
pub enum TuiError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("the terminal: {0}")]
    Terminal(#[from] std::io::Error),
    #[error("{0}")]
    Worker(String),
}

/// Set by SIGTERM, SIGHUP or SIGINT: the loop quits as `q` does.
static SIGNALLED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Panics on other threads than the screen's, kept to print once the
/// terminal is restored (printed at once they would land on the screen).
static OTHER_PANICS: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());

/// How long the screen shows a fatal error before it ends.
const FATAL_PAUSE: Duration = Duration::from_millis(1500);

/// What the TUI opens with.
#[derive(Clone, Debug, Default)]
pub struct TuiOptions {
    pub device: DeviceKind,
    /// Loaded at the start.
    pub checkpoint: Option<PathBuf>,
    pub places: Places,
}

/// Runs the TUI until the user quits; returns what is left to say once
/// the terminal is back (each background session's end: a training
/// session stopped by the quit names its checkpoint and the command that
/// continues it).
pub fn run(options: TuiOptions) -> Result<Vec<String>, TuiError> {
    theme::set_no_colour(theme::no_colour_asked());
    let worker = Worker::new(options.device)?;
    let mut app = App::new(worker, options.places);
    if let Some(dir) = options.checkpoint {
        app.send(Command::Load(dir));
    }
    let _ = ctrlc::set_handler(|| {
        if SIGNALLED.swap(true, std::sync::atomic::Ordering::SeqCst) {
            ratatui::restore();
            let _ = writeln!(
                std::io::stderr(),
                "interrupted again: quitting without waiting for the sessions"
            );
            std::process::exit(130);
        }
    });
    let mut terminal = ratatui::init();
    let screen = std::thread::current().id();
    let restore_and_report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if std::thread::current().id() == screen {
            restore_and_report(info);
        } else if let Ok(mut panics) = OTHER_PANICS.lock() {
            panics.push(info.to_string());
        }
    }));
    let result = event_loop(&mut terminal, &mut app);
    ratatui::restore();
    let _ = std::panic::take_hook();
    for panic in OTHER_PANICS.lock().map(|p| p.clone()).unwrap_or_default() {
        let _ = writeln!(std::io::stderr(), "{panic}");
    }
    result.map(|()| app.farewell())
}

fn event_loop(terminal: &mut ratatui::DefaultTerminal, app: &mut App) -> Result<(), TuiError> {
    let mut next_frame = Instant::now();
    // Once the terminal is gone (its window closed, the ssh connection
    // dropped) nothing is drawn or read again: the app quits as `q` does,
    // its sessions saving what a quit saves, and the loop ends.
    let mut gone = false;
    loop {
        app.update();
        if let Some(text) = app.fatal.clone() {
            if !gone {
                terminal.draw(|frame| view::draw(frame, app))?;
                std::thread::sleep(FATAL_PAUSE);
            }
            return Err(TuiError::Worker(text));
        }
        if (gone || SIGNALLED.load(std::sync::atomic::Ordering::SeqCst)) && !app.quitting {
            app.quit_on_signal();
        }
        app.tick(Instant::now());
        if (app.quit || app.quitting) && !app.busy() {
            return Ok(());
        }
        if gone {
            std::thread::sleep(FRAME);
            continue;
        }
        let now = Instant::now();
        if now >= next_frame {
            if terminal.draw(|frame| view::draw(frame, app)).is_err() && terminal_gone(Duration::ZERO) {
                gone = true;
                continue;
            }
            next_frame = now + FRAME;
        }
        // Keys as they come, but no later than the next frame. We wait on
        // the terminal ourselves: crossterm, reading a terminal that has
        // hung up, gets end of file again and again without returning (a
        // TUI left behind by a closed terminal once spun a core for 37
        // minutes), so its reader is asked only when there is input.
        match wait_for_input(next_frame.saturating_duration_since(Instant::now())) {
            Input::Gone => gone = true,
            Input::None => {}
            Input::Ready => {
                if event::poll(Duration::ZERO)? {
                    match event::read()? {
                        Event::Key(key) => app.handle_key(key),
                        Event::Resize(_, _) => next_frame = Instant::now(),
                        _ => {}
                    }
                }
            }
        }
    }
}

/// What the terminal has for us within a wait.
enum Input {
    Ready,
    None,
    /// Hung up, or reading it fails for good.
    Gone,
}

/// Waits up to `timeout` for input on the terminal (standard input, which
/// `delaylab` checks is one before it opens the screen).
fn wait_for_input(timeout: Duration) -> Input {
    let mut fd = libc::pollfd {
        fd: 0,
        events: libc::POLLIN,
        revents: 0,
    };
    let millis = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd, for the duration of the call.
    let ready = unsafe { libc::poll(&mut fd, 1, millis) };
    if ready < 0 {
        // A signal (SIGWINCH, SIGTERM) cut the wait short: look again next
        // time round.
        return Input::None;
    }
    if fd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
        return Input::Gone;
    }
    // A hung-up terminal polls as POLLHUP (Linux: every event at once), so
    // readable here is input.
    if fd.revents & libc::POLLIN == 0 {
        return Input::None;
    }
    Input::Ready
}

/// Whether the terminal has hung up (for a failed draw: a full pipe or a
/// passing error is not the end).
fn terminal_gone(timeout: Duration) -> bool {
    matches!(wait_for_input(timeout), Input::Gone)
}
