//! `delaylab` with no arguments: the interactive screen (ratatui over
//! crossterm). The workspace runs on a worker thread ([`Worker`]); this
//! thread reads keys, sends commands, takes in reports and draws, about
//! 30 times a second. The terminal is restored on quit, on error and on
//! panic (ratatui's init installs the hook).

pub mod app;
pub mod picture;
pub mod theme;
pub mod view;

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
}

/// What the TUI opens with.
#[derive(Clone, Debug, Default)]
pub struct TuiOptions {
    pub device: DeviceKind,
    /// Loaded at the start.
    pub checkpoint: Option<PathBuf>,
    pub places: Places,
}

/// Runs the TUI until the user quits.
pub fn run(options: TuiOptions) -> Result<(), TuiError> {
    let worker = Worker::new(options.device)?;
    let mut app = App::new(worker, options.places);
    if let Some(dir) = options.checkpoint {
        app.send(Command::Load(dir));
    }
    let mut terminal = ratatui::init();
    let result = event_loop(&mut terminal, &mut app);
    ratatui::restore();
    result
}

fn event_loop(terminal: &mut ratatui::DefaultTerminal, app: &mut App) -> Result<(), TuiError> {
    let mut next_frame = Instant::now();
    loop {
        app.update();
        app.tick(Instant::now());
        if (app.quit || app.quitting) && !app.busy() {
            return Ok(());
        }
        let now = Instant::now();
        if now >= next_frame {
            terminal.draw(|frame| view::draw(frame, app))?;
            next_frame = now + FRAME;
        }
        // Keys as they come, but no later than the next frame.
        if event::poll(next_frame.saturating_duration_since(Instant::now()))? {
            match event::read()? {
                Event::Key(key) => app.handle_key(key),
                Event::Resize(_, _) => next_frame = Instant::now(),
                _ => {}
            }
        }
    }
}
