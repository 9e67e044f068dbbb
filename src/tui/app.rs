//! The TUI's state and what keys do to it. Everything that computes runs
//! in the workspace on its worker thread; the app sends it commands (the
//! same language as the REPL) and keeps the latest report to draw.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::checkpoint::CheckpointMeta;
use crate::command::{self, Command, ImagineMode};
use crate::session::catalog::{CheckpointEntry, ScenarioEntry};
use crate::session::worker::{Report, Worker};
use crate::session::{JobState, JobView, Reply, Snapshot};
use crate::strategy::Strategy;

mod keys;

/// The screens, in the order of their number keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tab {
    Live,
    Latent,
    Sessions,
    Checkpoints,
}

impl Tab {
    pub const ALL: [Tab; 4] = [Tab::Live, Tab::Latent, Tab::Sessions, Tab::Checkpoints];

    pub fn title(self) -> &'static str {
        match self {
            Tab::Live => "Live",
            Tab::Latent => "Latent",
            Tab::Sessions => "Sessions",
            Tab::Checkpoints => "Checkpoints",
        }
    }

    fn index(self) -> usize {
        Tab::ALL.iter().position(|&t| t == self).expect("listed")
    }
}

/// Playback speeds, in steps per second.
pub const SPEEDS: [f64; 9] = [1.0, 2.0, 5.0, 10.0, 15.0, 30.0, 60.0, 120.0, 240.0];
const DEFAULT_SPEED: usize = 3;
/// At most this many steps are asked for in one go, so the picture moves.
const MOST_STEPS_AT_ONCE: usize = 8;

/// Which list of the sessions screen the arrow keys move in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SessionsFocus {
    Scenarios,
    Jobs,
}

/// Where the TUI looks for checkpoints and scenarios.
#[derive(Clone, Debug)]
pub struct Places {
    pub checkpoints: Vec<PathBuf>,
    pub scenarios: PathBuf,
}

impl Default for Places {
    fn default() -> Self {
        Self {
            checkpoints: vec![PathBuf::from("checkpoints"), PathBuf::from("runs")],
            scenarios: PathBuf::from("scenarios"),
        }
    }
}

/// The last thing said to the user.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Message {
    pub text: String,
    pub error: bool,
}

/// The most messages the log keeps (the oldest go first).
pub const LOG_LENGTH: usize = 1000;

/// What Enter on a scenario would start, shown first for a yes.
#[derive(Clone, Debug, PartialEq)]
pub struct Confirm {
    pub command: Command,
    /// What it is: runs, steps, what is done, the estimate.
    pub text: String,
}

pub struct App {
    worker: Worker,
    /// One flag per request in flight, in order: whether a person typed it
    /// (its whole output then opens in a window).
    typed: std::collections::VecDeque<bool>,
    places: Places,
    pub tab: Tab,
    pub snapshot: Snapshot,
    pub loaded: Option<(PathBuf, CheckpointMeta)>,
    pub jobs: Vec<JobView>,
    pub message: Message,
    /// A command's longer output, shown over the screen until a key.
    pub output: Option<String>,
    /// Every message said, oldest first: the status line shows the last,
    /// cut to the screen's width; `m` opens them all.
    pub log: Vec<Message>,
    pub log_open: bool,
    /// What Enter on a scenario would start, waiting for Enter or `y`.
    pub confirm: Option<Confirm>,
    /// How far the open window (keys, output, messages) is scrolled.
    pub scroll: usize,
    /// The most the open window can scroll, as last drawn (the view sets
    /// it: only it knows the window's height).
    pub scroll_limit: std::cell::Cell<usize>,
    pub playing: bool,
    pub speed: usize,
    last_step: Option<Instant>,
    last_refresh: Option<Instant>,
    pub help: bool,
    /// The command line being typed after `:`.
    pub prompt: Option<String>,
    /// The observation channel the latent screen plots.
    pub channel: usize,
    pub checkpoints: Vec<CheckpointEntry>,
    pub checkpoint_selected: usize,
    pub scenarios: Vec<ScenarioEntry>,
    pub scenario_selected: usize,
    pub job_selected: usize,
    pub sessions_focus: SessionsFocus,
    /// The workspace has said goodbye.
    pub quit: bool,
    /// The user asked to quit.
    pub quitting: bool,
    /// The workspace ended on an internal error (a panic on its thread):
    /// the screen shows it, then ends.
    pub fatal: Option<String>,
}

impl App {
    pub fn new(worker: Worker, places: Places) -> Self {
        let mut app = Self {
            worker,
            typed: std::collections::VecDeque::new(),
            places,
            tab: Tab::Live,
            snapshot: Snapshot::default(),
            loaded: None,
            jobs: Vec::new(),
            message: Message {
                text: "? for keys, : for a command".into(),
                error: false,
            },
            output: None,
            log: Vec::new(),
            log_open: false,
            confirm: None,
            scroll: 0,
            scroll_limit: std::cell::Cell::new(0),
            playing: false,
            speed: DEFAULT_SPEED,
            last_step: None,
            last_refresh: None,
            help: false,
            prompt: None,
            channel: 0,
            checkpoints: Vec::new(),
            checkpoint_selected: 0,
            scenarios: Vec::new(),
            scenario_selected: 0,
            job_selected: 0,
            sessions_focus: SessionsFocus::Scenarios,
            quit: false,
            quitting: false,
            fatal: None,
        };
        app.rescan();
        app.refresh();
        app
    }

    fn refresh(&mut self) {
        self.typed.push_back(false);
        self.worker.refresh();
    }

    /// Asks the worker to look for checkpoints and scenarios again.
    pub fn rescan(&mut self) {
        self.typed.push_back(false);
        self.worker
            .scan(self.places.checkpoints.clone(), self.places.scenarios.clone());
    }

    /// Sends a command to the workspace.
    pub fn send(&mut self, command: Command) {
        self.typed.push_back(false);
        self.worker.execute(command);
    }

    fn send_typed(&mut self, command: Command) {
        self.typed.push_back(true);
        self.worker.execute(command);
    }

    /// Takes in the reports that have arrived.
    pub fn update(&mut self) {
        for report in self.worker.poll() {
            self.apply(report);
        }
    }

    /// Waits for every command sent to be answered (for tests and
    /// scripted use).
    pub fn settle(&mut self) {
        for report in self.worker.settle() {
            self.apply(report);
        }
    }

    pub fn busy(&self) -> bool {
        self.worker.in_flight() > 0
    }

    fn apply(&mut self, report: Report) {
        let typed = self.typed.pop_front().unwrap_or(false);
        if report.fatal {
            let text = report.result.err().unwrap_or_default();
            self.playing = false;
            self.tell(text.clone(), true);
            self.fatal = Some(text);
            return;
        }
        let loaded_before = self.loaded.as_ref().map(|(dir, _)| dir.clone());
        self.snapshot = report.snapshot;
        self.loaded = report.loaded;
        self.jobs = report.jobs;
        self.job_selected = self.job_selected.min(self.jobs.len().saturating_sub(1));
        if self.loaded.as_ref().map(|(dir, _)| dir.clone()) != loaded_before {
            self.channel = 0;
        }
        self.channel = self.channel.min(self.snapshot.channels.len().saturating_sub(1));
        if let Some(catalog) = report.catalog {
            self.checkpoints = catalog.checkpoints;
            self.checkpoint_selected = self.checkpoint_selected.min(self.checkpoints.len().saturating_sub(1));
            self.scenarios = catalog.scenarios;
            self.scenario_selected = self.scenario_selected.min(self.scenarios.len().saturating_sub(1));
        }
        let Some(command) = report.command else {
            return;
        };
        match report.result {
            Ok(Reply::Text(text)) => {
                // Steps of the playback speak through the screen itself.
                if matches!(command, Command::Step(_)) && !text.is_empty() && self.playing {
                    return;
                }
                let mut lines = text.lines();
                let first = lines.next().unwrap_or("").to_string();
                if lines.next().is_some() && typed {
                    self.output = Some(text.clone());
                    self.scroll = 0;
                }
                self.message = Message {
                    text: first,
                    error: false,
                };
                self.log_message(Message { text, error: false });
            }
            Ok(Reply::Quit) => self.quit = true,
            Err(text) => {
                self.playing = false;
                self.tell(text, true);
            }
        }
    }

    /// Moves playback on: asks for the steps that are due at `now`, and
    /// for a refresh of the sessions now and then.
    pub fn tick(&mut self, now: Instant) {
        if self.busy() {
            return;
        }
        if self.playing && self.loaded.is_some() {
            if self.snapshot.over {
                self.send(Command::Reset(None));
                self.last_step = Some(now);
                return;
            }
            let last = *self.last_step.get_or_insert(now);
            let due = (now - last).as_secs_f64() * SPEEDS[self.speed];
            if due >= 1.0 {
                let n = (due as usize).min(MOST_STEPS_AT_ONCE);
                self.send(Command::Step(n));
                self.last_step = Some(if due as usize > MOST_STEPS_AT_ONCE {
                    now
                } else {
                    last + Duration::from_secs_f64(n as f64 / SPEEDS[self.speed])
                });
            }
            return;
        }
        let stale = self.last_refresh.is_none_or(|t| now - t >= Duration::from_millis(250));
        if stale && (self.tab == Tab::Sessions || self.jobs_running()) {
            self.refresh();
            self.last_refresh = Some(now);
        }
    }

    fn jobs_running(&self) -> bool {
        self.jobs.iter().any(|j| matches!(j.status.state, JobState::Running(_)))
    }

    /// Whether the loaded checkpoint's networks can act with `strategy`
    /// (and why not), as the workspace reported.
    pub fn availability(&self, strategy: Strategy) -> Result<(), String> {
        match self.snapshot.strategies.iter().find(|(s, _)| *s == strategy) {
            Some((_, available)) => available.clone(),
            None => Err("no checkpoint loaded".into()),
        }
    }

    fn say(&mut self, text: impl Into<String>, error: bool) {
        self.tell(text.into(), error);
    }

    /// Shows a message on the status line and keeps it in the log.
    fn tell(&mut self, text: String, error: bool) {
        let message = Message { text, error };
        self.log_message(message.clone());
        self.message = message;
    }

    fn log_message(&mut self, message: Message) {
        if message.text.is_empty() || self.log.last() == Some(&message) {
            return;
        }
        if self.log.len() == LOG_LENGTH {
            self.log.remove(0);
        }
        self.log.push(message);
    }

    /// Whether a window covers the screen (keys, output, messages, a
    /// confirmation).
    pub fn window_open(&self) -> bool {
        self.help || self.output.is_some() || self.log_open || self.confirm.is_some()
    }

    /// What the screen leaves to say once it has closed: each session's
    /// end (a training session stopped by the quit says where its
    /// checkpoint is and how to go on).
    pub fn farewell(&self) -> Vec<String> {
        self.jobs
            .iter()
            .map(|j| format!("session {} ({}): {}", j.id, j.label, j.status.state))
            .collect()
    }

    fn set_tab(&mut self, tab: Tab) {
        self.tab = tab;
        if tab == Tab::Latent && self.loaded.is_some() && self.snapshot.imagine == ImagineMode::Off {
            self.send(Command::Imagine(ImagineMode::Follow));
        }
        if tab == Tab::Sessions || tab == Tab::Checkpoints {
            self.rescan();
        }
    }

    /// What a key does.
    pub fn handle_key(&mut self, key: KeyEvent) {
        if key.kind != KeyEventKind::Press {
            return;
        }
        if key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL) {
            self.quit();
            return;
        }
        if let Some(line) = self.prompt.as_mut() {
            match key.code {
                KeyCode::Esc => self.prompt = None,
                KeyCode::Enter => {
                    let line = std::mem::take(line);
                    self.prompt = None;
                    self.run_line(&line);
                }
                KeyCode::Backspace => {
                    line.pop();
                }
                KeyCode::Tab => {
                    // A command name, or a word its argument takes (a
                    // strategy, a mode), when only one fits.
                    let (start, found) = command::completion(line);
                    if let command::Completion::Words(words) = found
                        && let [only] = words.as_slice()
                    {
                        line.truncate(start);
                        line.push_str(only);
                        line.push(' ');
                    }
                }
                KeyCode::Char(c) => line.push(c),
                _ => {}
            }
            return;
        }
        if self.window_open() {
            self.window_key(key.code);
            if !matches!(key.code, KeyCode::Char('q')) || self.window_open() {
                return;
            }
        }
        match key.code {
            KeyCode::Char('q') => self.quit(),
            KeyCode::Char('?') => {
                self.help = true;
                self.scroll = 0;
            }
            KeyCode::Char('m') => {
                self.log_open = true;
                // The newest at the bottom, in view.
                self.scroll = usize::MAX;
            }
            KeyCode::Char(':') => self.prompt = Some(String::new()),
            KeyCode::Tab => self.set_tab(Tab::ALL[(self.tab.index() + 1) % Tab::ALL.len()]),
            KeyCode::BackTab => self.set_tab(Tab::ALL[(self.tab.index() + Tab::ALL.len() - 1) % Tab::ALL.len()]),
            KeyCode::Char(c @ '1'..='4') => self.set_tab(Tab::ALL[c as usize - '1' as usize]),
            _ => match self.tab {
                Tab::Live | Tab::Latent => self.episode_key(key.code),
                Tab::Sessions => self.sessions_key(key.code),
                Tab::Checkpoints => self.checkpoints_key(key.code),
            },
        }
    }

    /// Quits as `q` does (a termination signal arrived).
    pub fn quit_on_signal(&mut self) {
        if !self.quitting {
            self.quit();
        }
    }

    /// Makes the worker's next command panic (the tests of what a panic
    /// does).
    #[doc(hidden)]
    pub fn inject_worker_panic(&self) {
        self.worker.inject_panic();
    }

    fn quit(&mut self) {
        self.playing = false;
        self.quitting = true;
        self.say("quitting: stopping the sessions cleanly", false);
        self.send(Command::Quit);
    }

    /// Runs a typed command line.
    fn run_line(&mut self, line: &str) {
        match command::parse(line) {
            Ok(Some(command)) => {
                if let Command::Load(_) = command {
                    self.playing = false;
                }
                self.send_typed(command);
            }
            Ok(None) => {}
            Err(e) => self.say(e.to_string(), true),
        }
    }

    fn needs_checkpoint(&mut self) -> bool {
        if self.loaded.is_none() {
            self.say("no checkpoint loaded: press 4 to pick one, or 3 to train one", true);
            self.set_tab(Tab::Checkpoints);
            return true;
        }
        false
    }
}
