//! What keys do on each screen, and in an open window.

use ratatui::crossterm::event::KeyCode;

use super::*;

impl App {
    /// A key while a window is open: the arrows, Page Up/Down, Home and
    /// End scroll it; a confirmation takes Enter or `y` as yes; any other
    /// key closes the window (`q` then quits, as outside it).
    pub(super) fn window_key(&mut self, code: KeyCode) {
        let limit = self.scroll_limit.get();
        let scroll = self.scroll.min(limit);
        match code {
            KeyCode::Up => self.scroll = scroll.saturating_sub(1),
            KeyCode::Down => self.scroll = (scroll + 1).min(limit),
            KeyCode::PageUp => self.scroll = scroll.saturating_sub(10),
            KeyCode::PageDown => self.scroll = (scroll + 10).min(limit),
            KeyCode::Home => self.scroll = 0,
            KeyCode::End => self.scroll = limit,
            _ => {
                if let Some(confirm) = self.confirm.take() {
                    if matches!(code, KeyCode::Enter | KeyCode::Char('y')) {
                        self.send(confirm.command);
                        self.sessions_focus = SessionsFocus::Jobs;
                        self.job_selected = self.jobs.len();
                    } else {
                        self.say("not started", false);
                    }
                }
                self.help = false;
                self.output = None;
                self.log_open = false;
                self.scroll = 0;
            }
        }
    }

    pub(super) fn episode_key(&mut self, code: KeyCode) {
        let strategy = |c| match c {
            'E' => Some(Strategy::Extended),
            'M' => Some(Strategy::Memoryless),
            'L' => Some(Strategy::Latent),
            'A' => Some(Strategy::Agnostic),
            'S' => Some(Strategy::Sac),
            'U' => Some(Strategy::SacAugmented),
            'C' => Some(Strategy::DcAc),
            _ => None,
        };
        match code {
            // Changes, not values: a burst of keys is applied in order to
            // the session's own delay, whatever the last report said.
            KeyCode::Char(']') | KeyCode::Right => self.send(Command::DelayBy(1)),
            KeyCode::Char('[') | KeyCode::Left => self.send(Command::DelayBy(-1)),
            KeyCode::Char('+' | '=') => {
                self.speed = (self.speed + 1).min(SPEEDS.len() - 1);
                self.say(format!("{} steps per second", SPEEDS[self.speed]), false);
            }
            KeyCode::Char('-') => {
                self.speed = self.speed.saturating_sub(1);
                self.say(format!("{} steps per second", SPEEDS[self.speed]), false);
            }
            KeyCode::Up if self.tab == Tab::Latent => self.channel = self.channel.saturating_sub(1),
            KeyCode::Down if self.tab == Tab::Latent => {
                self.channel = (self.channel + 1).min(self.snapshot.channels.len().saturating_sub(1));
            }
            _ if self.needs_checkpoint() => {}
            KeyCode::Char(' ') => {
                self.playing = !self.playing;
                self.last_step = None;
                self.say(if self.playing { "playing" } else { "paused" }, false);
            }
            KeyCode::Char('n' | '.') => {
                self.playing = false;
                self.send(Command::Step(1));
            }
            KeyCode::Char('r') => self.send(Command::Reset(None)),
            KeyCode::Char('s') => self.send(Command::NextStrategy),
            KeyCode::Char(c) if strategy(c).is_some() => {
                let wanted = strategy(c).expect("matched");
                match self.availability(wanted) {
                    Ok(()) => self.send(Command::Strategy(wanted)),
                    Err(why) => self.say(format!("{} is unavailable: {why}", wanted.name()), true),
                }
            }
            KeyCode::Char('v') => self.send(Command::ToggleMode),
            KeyCode::Char('i') => self.send(Command::ToggleImagine(ImagineMode::Follow)),
            KeyCode::Char('f') => self.send(Command::ToggleImagine(ImagineMode::Freeze)),
            _ => {}
        }
    }

    pub(super) fn sessions_key(&mut self, code: KeyCode) {
        match code {
            KeyCode::Left => self.sessions_focus = SessionsFocus::Scenarios,
            KeyCode::Right => self.sessions_focus = SessionsFocus::Jobs,
            KeyCode::Up => match self.sessions_focus {
                SessionsFocus::Scenarios => self.scenario_selected = self.scenario_selected.saturating_sub(1),
                SessionsFocus::Jobs => self.job_selected = self.job_selected.saturating_sub(1),
            },
            KeyCode::Down => match self.sessions_focus {
                SessionsFocus::Scenarios => {
                    self.scenario_selected = (self.scenario_selected + 1).min(self.scenarios.len().saturating_sub(1));
                }
                SessionsFocus::Jobs => {
                    self.job_selected = (self.job_selected + 1).min(self.jobs.len().saturating_sub(1));
                }
            },
            KeyCode::Enter if self.sessions_focus == SessionsFocus::Jobs => {
                if let Some(job) = self.jobs.get(self.job_selected) {
                    self.output = Some(format!("session {}: {}\n\n{}", job.id, job.label, job.status.state));
                    self.scroll = 0;
                }
            }
            KeyCode::Enter => {
                let Some(entry) = self.scenarios.get(self.scenario_selected) else {
                    return;
                };
                match crate::tui::confirm::scenario_confirmation(entry) {
                    Ok(Some(confirm)) => self.confirm = Some(confirm),
                    // Nothing to start: every run is finished; its results.
                    Ok(None) => {
                        self.output = Some(crate::tui::confirm::finished_scenario(entry));
                        self.scroll = 0;
                    }
                    Err(text) => self.say(text, true),
                }
            }
            KeyCode::Char('e') => self.send(Command::Eval {
                episodes: None,
                delays: None,
            }),
            KeyCode::Char('c') => {
                if let Some(job) = self.jobs.get(self.job_selected) {
                    let id = job.id;
                    self.say(format!("cancelling session {id} (a checkpoint is kept)"), false);
                    self.send(Command::Cancel(id));
                }
            }
            _ => {}
        }
    }

    pub(super) fn checkpoints_key(&mut self, code: KeyCode) {
        match code {
            KeyCode::Up => self.checkpoint_selected = self.checkpoint_selected.saturating_sub(1),
            KeyCode::Down => {
                self.checkpoint_selected = (self.checkpoint_selected + 1).min(self.checkpoints.len().saturating_sub(1));
            }
            KeyCode::Char('R') => {
                self.rescan();
                self.say(format!("{} checkpoints found", self.checkpoints.len()), false);
            }
            KeyCode::Enter => {
                if let Some(entry) = self.checkpoints.get(self.checkpoint_selected) {
                    let dir = entry.dir.clone();
                    self.playing = false;
                    self.send(Command::Load(dir));
                    self.tab = Tab::Live;
                }
            }
            _ => {}
        }
    }
}
