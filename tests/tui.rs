//! The TUI driven by key sequences and drawn on ratatui's TestBackend,
//! checked against insta snapshots (tests/snapshots/). The app runs its
//! real workspace on a worker thread; `settle` waits for its answers, so
//! each snapshot shows a state that is fully reached.
//!
//! Live episodes are seeded (the same seed plays the same episode), so
//! their numbers repeat on the same kind of machine. A change of CPU may
//! move a rounded digit; `cargo insta review` shows what moved.

mod common;

use std::path::{Path, PathBuf};

use common::repo;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use delaylab::model::device::DeviceKind;
use delaylab::session::JobState;
use delaylab::session::worker::Worker;
use delaylab::tui::{App, Places, Tab, view};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// burn's random numbers are shared by the process: one test at a time,
/// so that each episode's samples come from its own seed.
static SERIAL: Mutex<()> = Mutex::new(());

/// A `checkpoints` folder holding only the shipped cartpole checkpoint
/// (linked), so that the screens do not change when checkpoints/ gains
/// others.
fn checkpoint_root() -> PathBuf {
    static ROOT: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    let dir = ROOT.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("checkpoints")).unwrap();
        std::os::unix::fs::symlink(
            repo("checkpoints/cartpole-balance"),
            dir.path().join("checkpoints/cartpole-balance"),
        )
        .unwrap();
        dir
    });
    dir.path().join("checkpoints")
}

fn app_with(scenarios: &Path) -> App {
    let worker = Worker::new(DeviceKind::Flex).unwrap();
    let mut app = App::new(
        worker,
        Places {
            checkpoints: vec![checkpoint_root()],
            scenarios: scenarios.to_path_buf(),
        },
    );
    app.settle();
    app
}

fn app() -> App {
    app_with(&repo("scenarios"))
}

fn press(app: &mut App, keys: &str) {
    for c in keys.chars() {
        app.handle_key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE));
        app.settle();
    }
}

fn key(app: &mut App, code: KeyCode) {
    app.handle_key(KeyEvent::new(code, KeyModifiers::NONE));
    app.settle();
}

fn render(app: &App, width: u16, height: u16) -> String {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
    terminal.draw(|frame| view::draw(frame, app)).unwrap();
    // Paths differ between checkouts.
    terminal
        .backend()
        .to_string()
        .replace(&repo("").display().to_string(), "<repo>")
}

fn load_cartpole(app: &mut App) {
    press(app, "4");
    let index = app
        .checkpoints
        .iter()
        .position(|c| c.dir.ends_with("cartpole-balance"))
        .expect("the shipped checkpoint");
    for _ in 0..index {
        key(app, KeyCode::Down);
    }
    key(app, KeyCode::Enter);
    assert_eq!(app.tab, Tab::Live);
    assert!(app.loaded.is_some(), "{:?}", app.message);
}

#[test]
fn the_first_screen_offers_to_load_or_train() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let app = app();
    insta::assert_snapshot!("first_screen", render(&app, 80, 24));
}

#[test]
fn question_mark_opens_the_keys_and_any_key_closes_them() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    press(&mut app, "?");
    assert!(app.help);
    insta::assert_snapshot!("help", render(&app, 80, 24));
    press(&mut app, "x");
    assert!(!app.help);
}

#[test]
fn the_picker_loads_a_checkpoint_and_the_delay_and_strategy_change() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    press(&mut app, "4");
    insta::assert_snapshot!("picker", render(&app, 80, 24));
    load_cartpole(&mut app);
    insta::assert_snapshot!("loaded", render(&app, 80, 24));

    // Three steps later, then a new episode with Latent.
    press(&mut app, "v]]]");
    assert_eq!(app.snapshot.delay, 3);
    press(&mut app, "nnnnn");
    assert_eq!(app.snapshot.t, 5);
    assert_eq!(app.snapshot.obs_time, 2);
    insta::assert_snapshot!("delay_3_after_5_steps", render(&app, 80, 24));

    press(&mut app, "L");
    assert_eq!(app.snapshot.strategy, Some(delaylab::strategy::Strategy::Latent));
    // The Agnostic checkpoint has no Extended actor: refused, with the reason.
    press(&mut app, "E");
    assert!(app.message.error);
    assert!(app.message.text.contains("unavailable"), "{}", app.message.text);
    insta::assert_snapshot!("latent_and_extended_refused", render(&app, 80, 24));

    // The same screen on a larger terminal and on a tiny one draws.
    render(&app, 160, 50);
    render(&app, 20, 6);
}

/// Keys pressed faster than the worker answers: each is a change applied
/// in order to the session's own state, so none is lost (six quick `]`
/// once took the delay from 0 to 1).
#[test]
fn a_burst_of_keys_without_a_redraw_takes_every_step() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    load_cartpole(&mut app);
    let burst = |app: &mut App, keys: &str| {
        for c in keys.chars() {
            app.handle_key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE));
        }
        app.settle();
    };
    burst(&mut app, "]]]]]]");
    assert_eq!(app.snapshot.delay, 6);
    burst(&mut app, "]]");
    burst(&mut app, "[[[[[[[[[[[[");
    // Twelve steps down from 8 stop at 0, not below.
    assert_eq!(app.snapshot.delay, 0);
    burst(&mut app, "]]]][");
    assert_eq!(app.snapshot.delay, 3);

    // Strategy cycling: the Agnostic checkpoint acts as Agnostic,
    // Memoryless and Latent; three quick `s` go round to where they began.
    let start = app.snapshot.strategy;
    let allowed = app.snapshot.strategies.iter().filter(|(_, ok)| ok.is_ok()).count();
    burst(&mut app, &"s".repeat(allowed));
    assert_eq!(app.snapshot.strategy, start);
    burst(&mut app, "s");
    assert_ne!(app.snapshot.strategy, start);

    // Toggles: an even number of presses leaves the state as it was.
    let mode = app.snapshot.mode;
    burst(&mut app, "vvvv");
    assert_eq!(app.snapshot.mode, mode);
    burst(&mut app, "vvv");
    assert_ne!(app.snapshot.mode, mode);
    burst(&mut app, "iii");
    assert_eq!(app.snapshot.imagine, delaylab::command::ImagineMode::Follow);

    // Speed is the screen's own: two quick `+` are two steps up.
    let speed = app.speed;
    burst(&mut app, "++");
    assert_eq!(app.speed, speed + 2);
    burst(&mut app, "--");
    assert_eq!(app.speed, speed);
}

/// With `NO_COLOR` nothing on the screens is coloured, and the imagined
/// and the true curves still differ, by their glyphs.
#[test]
fn without_colour_nothing_is_coloured_and_the_curves_differ_by_glyph() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    load_cartpole(&mut app);
    press(&mut app, "]]]nnnnnn2");
    delaylab::tui::theme::set_no_colour(true);
    let mut coloured = Vec::new();
    for tab in ["1", "2", "3", "4"] {
        press(&mut app, tab);
        let mut terminal = Terminal::new(TestBackend::new(100, 30)).unwrap();
        terminal.draw(|frame| view::draw(frame, &app)).unwrap();
        let buffer = terminal.backend().buffer();
        for cell in buffer.content() {
            if cell.fg != ratatui::style::Color::Reset || cell.bg != ratatui::style::Color::Reset {
                coloured.push((tab, cell.symbol().to_string(), cell.fg));
            }
        }
        if tab == "2" {
            let text = render(&app, 100, 30);
            assert!(
                text.contains('•') && text.contains(delaylab::tui::theme::TRUTH_GLYPH),
                "{text}"
            );
        }
    }
    delaylab::tui::theme::set_no_colour(false);
    assert!(
        coloured.is_empty(),
        "coloured cells: {:?}",
        &coloured[..coloured.len().min(10)]
    );
}

#[test]
fn the_latent_screen_sets_imagination_against_the_truth() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    load_cartpole(&mut app);
    press(&mut app, "v]]]]nnnnnn");
    press(&mut app, "2");
    let trace = app
        .snapshot
        .latent
        .clone()
        .expect("opening the screen turns imagination on");
    assert_eq!(trace.anchor, 2);
    assert_eq!(trace.executed, 4);
    assert_eq!(trace.imagined.len(), 4 + delaylab::session::IMAGINE_BEYOND);
    insta::assert_snapshot!("latent", render(&app, 80, 24));

    // Frozen, the truth arrives to meet the imagination.
    press(&mut app, "f");
    assert_eq!(
        app.snapshot.imagine,
        delaylab::command::ImagineMode::Freeze,
        "{:?} {:?}",
        app.message,
        app.output
    );
    press(&mut app, "nnn");
    let frozen = app.snapshot.latent.clone().unwrap();
    assert_eq!((frozen.anchor, frozen.executed), (2, 7));
    key(&mut app, KeyCode::Down);
    assert_eq!(app.channel, 1);
    insta::assert_snapshot!("latent_frozen_channel_2", render(&app, 80, 24));
}

fn wait_for(app: &mut App, what: &str, done: impl Fn(&App) -> bool) {
    let start = Instant::now();
    while !done(app) {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
        app.tick(Instant::now());
        app.settle();
    }
}

#[test]
fn a_training_session_launches_from_a_scenario_and_cancels_keeping_its_checkpoint() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let scenarios = dir.path().join("scenarios");
    std::fs::create_dir(&scenarios).unwrap();
    let runs = dir.path().join("runs");
    common::long_training("short")
        .out_dir(&runs)
        .write(&scenarios, "short.ron");
    let mut app = app_with(&scenarios);
    press(&mut app, "3");
    insta::assert_snapshot!("sessions", render(&app, 80, 24));

    // Enter asks first: the runs, the steps, no estimate before any run
    // has trained; any other key does not start it.
    key(&mut app, KeyCode::Enter);
    let confirm = app.confirm.clone().expect("a confirmation");
    assert!(
        confirm.text.contains("1 run, 100000 environment steps each"),
        "{}",
        confirm.text
    );
    assert!(confirm.text.contains("no estimate yet"), "{}", confirm.text);
    insta::assert_snapshot!(
        "sessions_confirm",
        render(&app, 80, 24).replace(&dir.path().display().to_string(), "<tmp>")
    );
    key(&mut app, KeyCode::Esc);
    assert!(app.confirm.is_none() && app.jobs.is_empty());
    key(&mut app, KeyCode::Enter);
    key(&mut app, KeyCode::Enter);
    wait_for(&mut app, "training to pass its prefill", |app| {
        app.jobs
            .first()
            .and_then(|j| j.status.steps)
            .is_some_and(|(done, _)| done > 300)
    });
    press(&mut app, "c");
    wait_for(&mut app, "the cancelled state", |app| {
        matches!(app.jobs[0].status.state, JobState::Cancelled(_))
    });
    let JobState::Cancelled(text) = &app.jobs[0].status.state else {
        unreachable!()
    };
    assert!(text.contains("checkpoint kept"), "{text}");
    let kept = delaylab::session::catalog::find_checkpoints(std::slice::from_ref(&runs));
    assert_eq!(kept.len(), 1, "a checkpoint under {}", runs.display());
    assert!(kept[0].meta.as_ref().unwrap().env_steps > 300);

    // The top of the screen (the charts below depend on how far the run
    // got), less the session's line, whose step count varies in length.
    let screen = render(&app, 80, 24).replace(&dir.path().display().to_string(), "<tmp>");
    let lines: Vec<&str> = screen.lines().take(8).collect();
    assert!(lines[3].contains("cancelled: stopped at step"), "{}", lines[3]);
    let top: Vec<&str> = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 3)
        .map(|(_, l)| *l)
        .collect();
    insta::with_settings!({filters => vec![(r"\d+", "N")]}, {
        insta::assert_snapshot!("sessions_cancelled", top.join("\n"));
    });
    // What the screen leaves said when it closes: where the checkpoint is
    // and the command that continues it.
    let farewell = app.farewell().join("\n");
    assert!(
        farewell.contains("checkpoint kept in") && farewell.contains("delaylab study"),
        "{farewell}"
    );
    // The scenario now has an interrupted run: started again, it resumes
    // from the checkpoint, with an estimate from the run's own speed.
    app.rescan();
    app.settle();
    press(&mut app, "3");
    key(&mut app, KeyCode::Left);
    key(&mut app, KeyCode::Enter);
    let confirm = app.confirm.clone().expect("a confirmation");
    assert!(confirm.text.contains("1 interrupted (resumed"), "{}", confirm.text);
    assert!(confirm.text.contains("about "), "{}", confirm.text);
    key(&mut app, KeyCode::Char('y'));
    let before = kept[0].meta.as_ref().unwrap().env_steps;
    wait_for(&mut app, "the second session to resume", |app| {
        app.jobs
            .get(1)
            .and_then(|j| j.status.steps)
            .is_some_and(|(done, _)| done > before)
    });
    press(&mut app, "c");
    wait_for(&mut app, "the second cancel", |app| {
        matches!(app.jobs[1].status.state, JobState::Cancelled(_))
    });
}

/// Every message is kept: the status line shows the last one cut to the
/// screen, `m` opens them all, whole, and scrolls; so does the help at a
/// small terminal.
#[test]
fn messages_and_help_are_kept_whole_and_scroll() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    let long = format!("strategy {}", "x".repeat(150));
    press(&mut app, &format!(":{long}"));
    key(&mut app, KeyCode::Enter);
    assert!(app.message.error);
    press(&mut app, "m");
    assert!(app.log_open);
    let whole = app.log.last().unwrap().text.clone();
    assert!(whole.len() > 150, "{whole}");
    let screen = render(&app, 80, 24);
    // Wrapped, the whole message is on the screen: its end too.
    assert!(screen.contains("expected one of"), "{screen}");
    insta::assert_snapshot!("messages", render(&app, 80, 24));
    key(&mut app, KeyCode::Esc);
    assert!(!app.log_open);

    press(&mut app, "?");
    let top = render(&app, 60, 15);
    insta::assert_snapshot!("help_60x15", top);
    assert!(top.contains("scroll"), "{top}");
    assert!(top.contains("Keys 1-10/30"), "{top}");
    for _ in 0..40 {
        key(&mut app, KeyCode::Down);
    }
    assert!(app.help, "the arrows scroll, they do not close");
    let bottom = render(&app, 60, 15);
    assert!(bottom.contains("Esc"), "the last key is reached: {bottom}");
    assert!(!bottom.contains("1 2 3 4, Tab"), "{bottom}");
    key(&mut app, KeyCode::Home);
    assert!(render(&app, 60, 15).contains("1 2 3 4, Tab"));
    press(&mut app, "x");
    assert!(!app.help);
}

#[test]
fn typed_commands_run_and_bad_ones_say_why() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    press(&mut app, ":delay 7");
    assert_eq!(app.prompt.as_deref(), Some("delay 7"));
    key(&mut app, KeyCode::Enter);
    assert_eq!(app.snapshot.delay, 7);
    press(&mut app, ":dleay 2");
    key(&mut app, KeyCode::Enter);
    assert!(app.message.error);
    assert!(
        app.message.text.contains("unknown command `dleay`"),
        "{}",
        app.message.text
    );
    // Tab completes a command name.
    press(&mut app, ":str");
    key(&mut app, KeyCode::Tab);
    assert_eq!(app.prompt.as_deref(), Some("strategy "));
    key(&mut app, KeyCode::Esc);
    assert_eq!(app.prompt, None);
    // Without a checkpoint, playing asks for one.
    press(&mut app, "1 ");
    assert_eq!(app.tab, Tab::Checkpoints);
    assert!(app.message.error);
}

#[test]
fn q_quits_after_the_workspace_has_stopped() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut app = app();
    press(&mut app, "q");
    assert!(app.quit);
}

/// A pixel agent: the live screen shows the picture the agent sees beside
/// the true one, and the latent screen adds the world model's picture of
/// the present, in half blocks. Trains a very small 16 x 16 checkpoint
/// first (seconds); skips, saying why, where nothing renders.
#[test]
fn pixel_agents_show_seen_imagined_and_true_pictures() {
    use std::sync::atomic::AtomicBool;

    use delaylab::checkpoint::CHECKPOINT_DIR;
    use delaylab::train::{Quiet, TrainOptions, Trainer};

    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if let Err(why) = delaylab::env::pixels::availability() {
        eprintln!("skipped: no offscreen rendering here ({why})");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let text = common::ScenarioText::train("pix")
        .set("task", "\"dmc/cartpole-balance\"")
        .set("obs", "Pixels(size: 16)")
        .set("strategy", "Latent")
        .set("delay", "Constant(2)")
        .set("seed", "1")
        .set(
            "model",
            "(preset: \"tiny\", cnn_depth: 4, deter: 16, units: 16, layers: 1, stoch: 4, classes: 4, horizon: 3, \
             imagination_starts: 8)",
        )
        .set(
            "train",
            "(env_steps: 30, prefill: 20, envs: 1, batch: 2, seq_len: 4, train_ratio: 8, action_repeat: 4, \
             checkpoint_every: 0)",
        )
        .set("eval", "(episodes: 1, every: 0)")
        .out_dir(tmp.path())
        .text();
    let scenario = delaylab::scenario::parse(&text, &tmp.path().join("pix.ron")).unwrap();
    let run = &scenario.runs[0];
    let mut trainer = Trainer::new(run, None, "pix", TrainOptions::default()).unwrap();
    trainer.run(&mut Quiet, &AtomicBool::new(false)).unwrap();
    drop(trainer);

    let mut app = app();
    press(&mut app, &format!(":load {}", run.dir.join(CHECKPOINT_DIR).display()));
    key(&mut app, KeyCode::Enter);
    assert!(app.loaded.is_some(), "{:?}", app.message);
    let said = format!("{:?} {:?}", app.message.text, app.output);
    assert!(said.contains("from 16 x 16 pixels"), "{said}");
    press(&mut app, ":delay 2");
    key(&mut app, KeyCode::Enter);
    press(&mut app, "nnnnn");
    let s = &app.snapshot;
    assert_eq!((s.t, s.obs_time), (5, 3));
    assert_eq!((s.seen_frame.len(), s.true_frame.len()), (16 * 16 * 3, 16 * 16 * 3));
    let screen = render(&app, 80, 24);
    assert!(
        screen.contains(" sees o_3 ") && screen.contains(" truth o_5 "),
        "{screen}"
    );
    assert!(screen.matches('▀').count() > 100, "{screen}");

    press(&mut app, "2");
    let screen = render(&app, 80, 24);
    assert!(screen.contains(" imagined o_5 "), "{screen}");
    assert!(screen.matches('▀').count() > 150, "{screen}");
}

/// A model-free checkpoint: it acts, lists only its own kind's strategies,
/// and its latent screen says in words that there is nothing to imagine.
#[test]
fn a_baseline_checkpoint_acts_and_says_it_has_no_world_model() {
    use std::sync::atomic::AtomicBool;

    use delaylab::checkpoint::CHECKPOINT_DIR;
    use delaylab::train::{Quiet, TrainOptions, Trainer};

    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let text = common::ScenarioText::train("sac")
        .set("strategy", "SacAugmented")
        .set("delay", "Constant(2)")
        .set("seed", "1")
        .set("baseline", "(units: 16, layers: 1)")
        .set(
            "train",
            "(env_steps: 40, prefill: 20, envs: 1, batch: 8, seq_len: 2, train_ratio: 8, checkpoint_every: 0)",
        )
        .set("eval", "(episodes: 1, every: 0)")
        .out_dir(tmp.path())
        .text();
    let scenario = delaylab::scenario::parse(&text, &tmp.path().join("sac.ron")).unwrap();
    let run = &scenario.runs[0];
    let mut trainer = Trainer::new(run, None, "sac", TrainOptions::default()).unwrap();
    trainer.run(&mut Quiet, &AtomicBool::new(false)).unwrap();
    drop(trainer);

    let mut app = app();
    press(&mut app, &format!(":load {}", run.dir.join(CHECKPOINT_DIR).display()));
    key(&mut app, KeyCode::Enter);
    assert!(app.loaded.is_some(), "{:?}", app.message);
    press(&mut app, "nnn");
    let live = render(&app, 100, 30);
    assert!(live.contains("sac-augmented"), "{live}");
    assert!(!live.contains("extended"), "only the baselines' names:\n{live}");
    // A world-model strategy is refused with the reason.
    press(&mut app, "E");
    let said = format!("{:?}", app.message);
    assert!(said.contains("cannot act as Extended"), "{said}");
    press(&mut app, "2");
    let latent = render(&app, 100, 30);
    assert!(latent.contains("SAC-augmented is model-free"), "{latent}");
    press(&mut app, ":imagine follow");
    key(&mut app, KeyCode::Enter);
    let said = format!("{:?} {:?}", app.message.text, app.output);
    assert!(said.contains("no world model to imagine with"), "{said}");
}

#[test]
fn a_panic_on_the_worker_is_shown_as_an_error_and_ends_the_screen() {
    let mut app = app();
    app.inject_worker_panic();
    app.send(delaylab::command::Command::Show);
    app.settle();
    let text = app.fatal.clone().expect("the screen ends");
    assert!(
        text.contains("internal error") && text.contains("injected by a test"),
        "{text}"
    );
    let screen = render(&app, 120, 30);
    assert!(screen.contains("internal error"), "{screen}");
    // Commands after it go nowhere and wait for nothing.
    app.send(delaylab::command::Command::Show);
    app.settle();
    assert!(!app.busy());
}
