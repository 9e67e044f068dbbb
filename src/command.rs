//! The one command language of the REPL (and the TUI's prompt): a line is
//! a command name and its arguments, separated by spaces; `#` starts a
//! comment.

use std::fmt;
use std::path::PathBuf;

use crate::acting::ActMode;
use crate::strategy::Strategy;

/// Every command with a one-line description, for `help` and completion.
pub const COMMANDS: [(&str, &str); 16] = [
    (
        "load",
        "load DIR: load a checkpoint (a run directory or its checkpoint/)",
    ),
    (
        "delay",
        "delay D|+N|-N: observations arrive D steps late from the next step on (+N, -N: N steps more or fewer)",
    ),
    (
        "strategy",
        "strategy NAME|next: act as extended, memoryless, latent, agnostic, sac, sac-augmented or dcac (those the checkpoint allows; next: the next one it allows)",
    ),
    (
        "mode",
        "mode sample|mean|toggle: sample actions or take the policy's mean (toggle: the other one)",
    ),
    ("reset", "reset [SEED]: start a new episode"),
    ("step", "step [N]: take N steps of the live episode (default 1)"),
    ("run", "run N: play N whole episodes and print their returns"),
    (
        "show",
        "show: what the agent sees beside the truth, and the session's settings",
    ),
    (
        "eval",
        "eval [EPISODES] [at DELAYS] | eval SCENARIO: evaluate the checkpoint with the current strategy at the current delay (or at each of DELAYS: 0,4,8 or 0-20/5 or uniform:0-10), or an evaluation scenario's runs, in the background",
    ),
    ("train", "train SCENARIO: train a scenario's runs in the background"),
    ("sessions", "sessions: the background sessions and their state"),
    ("wait", "wait [ID]: wait until session ID (default: all) has ended"),
    (
        "cancel",
        "cancel ID: stop session ID (a training run saves a checkpoint first)",
    ),
    (
        "imagine",
        "imagine follow|freeze|off|toggle|toggle-freeze: set the world model's imagination against the truth (follow the delivered observation, or hold it while the episode goes on; toggle: on or off, toggle-freeze: frozen or following)",
    ),
    ("help", "help: this list"),
    ("quit", "quit: leave (running sessions are cancelled cleanly)"),
];

#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    Load(PathBuf),
    Delay(usize),
    /// The delay changed by this many steps (never below 0): a key's
    /// change, applied to the session's delay whatever it is by then.
    DelayBy(i64),
    Strategy(Strategy),
    /// The next strategy, in `Strategy::ALL`'s order, that the checkpoint
    /// can act as.
    NextStrategy,
    Mode(ActMode),
    /// Sampling if the session takes the mean, and the other way round.
    ToggleMode,
    Reset(Option<u64>),
    Step(usize),
    Run(usize),
    Show,
    /// Episodes (default 10) and the delays (default: the live one).
    Eval {
        episodes: Option<usize>,
        delays: Option<Vec<crate::delay::DelaySpec>>,
    },
    EvalScenario(PathBuf),
    Train(PathBuf),
    Sessions,
    Wait(Option<usize>),
    Cancel(usize),
    Imagine(ImagineMode),
    /// `Follow`: imagination on (following) if off, else off. `Freeze`:
    /// frozen if not, else following.
    ToggleImagine(ImagineMode),
    Help,
    Quit,
}

/// What the live session's latent probe does (`imagine ...`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ImagineMode {
    /// Nothing is imagined.
    #[default]
    Off,
    /// At every step, from the newest delivered observation.
    Follow,
    /// From the delivered observation at the moment of freezing, kept
    /// while the episode goes on, so the truth arrives to meet it.
    Freeze,
}

impl ImagineMode {
    pub fn name(self) -> &'static str {
        match self {
            ImagineMode::Off => "off",
            ImagineMode::Follow => "follow",
            ImagineMode::Freeze => "freeze",
        }
    }
}

/// A line that is not a command, with what was expected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct CommandError {
    pub message: String,
}

impl fmt::Display for CommandError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

fn error(message: impl Into<String>) -> CommandError {
    CommandError {
        message: message.into(),
    }
}

fn usage(name: &str) -> String {
    COMMANDS
        .iter()
        .find(|(n, _)| *n == name)
        .map_or_else(String::new, |(_, text)| format!(" (usage: {text})"))
}

fn number<T: std::str::FromStr>(name: &str, what: &str, text: &str) -> Result<T, CommandError> {
    text.parse()
        .map_err(|_| error(format!("{name}: `{text}` is not a {what}{}", usage(name))))
}

/// The most steps `step N` takes at once.
pub const MAX_STEPS: usize = 1_000_000;

/// A number from `min` to `max`.
fn bounded(name: &str, what: &str, text: &str, min: usize, max: usize) -> Result<usize, CommandError> {
    let value: usize = number(name, what, text)?;
    if value < min || value > max {
        return Err(error(format!(
            "{name}: {value} is out of range: the {what} must be from {min} to {max}{}",
            usage(name)
        )));
    }
    Ok(value)
}

/// Parses one line; `Ok(None)` for a blank line or a comment.
pub fn parse(line: &str) -> Result<Option<Command>, CommandError> {
    let line = line.split('#').next().unwrap_or("").trim();
    let mut words = line.split_whitespace();
    let Some(name) = words.next() else {
        return Ok(None);
    };
    let args: Vec<&str> = words.collect();
    let arity = |min: usize, max: usize| {
        if args.len() < min || args.len() > max {
            let expected = if min == max {
                format!("{min}")
            } else {
                format!("{min} to {max}")
            };
            Err(error(format!(
                "{name} takes {expected} argument{}, got {}{}",
                if max == 1 { "" } else { "s" },
                args.len(),
                usage(name)
            )))
        } else {
            Ok(())
        }
    };
    let command = match name {
        "load" => {
            arity(1, 1)?;
            Command::Load(PathBuf::from(args[0]))
        }
        "delay" => {
            arity(1, 1)?;
            if let Some(change) = args[0].strip_prefix('+').or_else(|| args[0].strip_prefix('-')) {
                let steps: usize = number(name, "number of steps", change)?;
                if steps > crate::delay::MAX_DELAY {
                    return Err(error(format!(
                        "delay: {steps} exceeds the maximum delay {}",
                        crate::delay::MAX_DELAY
                    )));
                }
                let steps = steps as i64;
                return Ok(Some(Command::DelayBy(if args[0].starts_with('-') {
                    -steps
                } else {
                    steps
                })));
            }
            // A random delay, in any form `eval ... at` takes, is refused
            // with where it can go.
            if args[0].parse::<usize>().is_err()
                && let Ok(spec) = crate::delay::DelaySpec::parse_one(args[0])
                && !matches!(spec, crate::delay::DelaySpec::Constant(_))
            {
                return Err(error(format!(
                    "delay: the live episode plays one constant delay; `eval at {}` evaluates the checkpoint at {}",
                    args[0],
                    spec.label()
                )));
            }
            let d: usize = number(name, "delay (a whole number of steps)", args[0])?;
            if d > crate::delay::MAX_DELAY {
                return Err(error(format!(
                    "delay: {d} exceeds the maximum delay {}",
                    crate::delay::MAX_DELAY
                )));
            }
            Command::Delay(d)
        }
        "strategy" => {
            arity(1, 1)?;
            if args[0] == "next" {
                return Ok(Some(Command::NextStrategy));
            }
            Command::Strategy(
                args[0]
                    .parse()
                    .map_err(|e: crate::strategy::UnknownStrategy| error(format!("strategy: {e}")))?,
            )
        }
        "mode" => {
            arity(1, 1)?;
            Command::Mode(match args[0] {
                "sample" => ActMode::Sample,
                "mean" => ActMode::Mean,
                "toggle" => return Ok(Some(Command::ToggleMode)),
                other => return Err(error(format!("mode: `{other}`: expected sample, mean or toggle"))),
            })
        }
        "reset" => {
            arity(0, 1)?;
            Command::Reset(args.first().map(|s| number(name, "seed", s)).transpose()?)
        }
        "step" => {
            arity(0, 1)?;
            Command::Step(
                args.first()
                    .map_or(Ok(1), |s| bounded(name, "number of steps", s, 1, MAX_STEPS))?,
            )
        }
        "run" => {
            arity(1, 1)?;
            Command::Run(bounded(
                name,
                "number of episodes",
                args[0],
                1,
                crate::scenario::MAX_EVAL_EPISODES,
            )?)
        }
        "show" => {
            arity(0, 0)?;
            Command::Show
        }
        "eval" => {
            // eval | eval N | eval at DELAYS | eval N at DELAYS | eval FILE.ron
            let (before, delays) = match args.iter().position(|a| *a == "at") {
                Some(i) => {
                    let list = args[i + 1..].join("");
                    if list.is_empty() {
                        return Err(error(format!("eval: `at` takes a list of delays{}", usage(name))));
                    }
                    let delays = crate::delay::DelaySpec::parse_list(&list).map_err(|e| error(format!("eval: {e}")))?;
                    (&args[..i], Some(delays))
                }
                None => (&args[..], None),
            };
            if before.len() > 1 {
                return Err(error(format!(
                    "eval takes 0 to 1 arguments before `at`, got {}{}",
                    before.len(),
                    usage(name)
                )));
            }
            if let Some(path) = before
                .first()
                .filter(|a| a.parse::<usize>().is_err() && a.ends_with(".ron"))
            {
                if delays.is_some() {
                    return Err(error(
                        "eval: a scenario has its own delays; `at` is for the loaded checkpoint",
                    ));
                }
                return Ok(Some(Command::EvalScenario(PathBuf::from(path))));
            }
            Command::Eval {
                episodes: before
                    .first()
                    .map(|s| bounded(name, "number of episodes", s, 1, crate::scenario::MAX_EVAL_EPISODES))
                    .transpose()?,
                delays,
            }
        }
        "train" => {
            arity(1, 1)?;
            Command::Train(PathBuf::from(args[0]))
        }
        "sessions" => {
            arity(0, 0)?;
            Command::Sessions
        }
        "wait" => {
            arity(0, 1)?;
            Command::Wait(args.first().map(|s| number(name, "session id", s)).transpose()?)
        }
        "cancel" => {
            arity(1, 1)?;
            Command::Cancel(number(name, "session id", args[0])?)
        }
        "imagine" => {
            arity(1, 1)?;
            Command::Imagine(match args[0] {
                "follow" | "on" => ImagineMode::Follow,
                "freeze" => ImagineMode::Freeze,
                "off" => ImagineMode::Off,
                "toggle" => return Ok(Some(Command::ToggleImagine(ImagineMode::Follow))),
                "toggle-freeze" => return Ok(Some(Command::ToggleImagine(ImagineMode::Freeze))),
                other => {
                    return Err(error(format!(
                        "imagine: `{other}`: expected follow, freeze, off, toggle or toggle-freeze"
                    )));
                }
            })
        }
        "help" | "?" => Command::Help,
        "quit" | "exit" => Command::Quit,
        other => {
            let names: Vec<&str> = COMMANDS.iter().map(|(n, _)| *n).collect();
            return Err(error(format!(
                "unknown command `{other}`{}; `help` lists them",
                crate::scenario::closest(other, names)
                    .first()
                    .map(|c| format!(" (did you mean `{c}`?)"))
                    .unwrap_or_default()
            )));
        }
    };
    Ok(Some(command))
}

/// Completions of the word being typed at the start of a line.
pub fn complete(prefix: &str) -> Vec<&'static str> {
    COMMANDS
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| n.starts_with(prefix))
        .collect()
}

/// What the word being typed can be, by the command before it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Completion {
    /// Nothing is offered (a number, a second argument, an unknown command).
    Nothing,
    /// One of these words (command names, strategies, modes).
    Words(Vec<&'static str>),
    /// A path on disk: a checkpoint's directory (`load`) or a scenario file
    /// (`train`, `eval`). The interface lists the file system.
    Path(PathKind),
}

/// The kind of path an argument names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathKind {
    /// A directory (a run or its `checkpoint/`).
    Checkpoint,
    /// A `.ron` file (or a directory on the way to one).
    Scenario,
}

/// What may complete the last word of `before` (the line up to the
/// cursor), with the byte offset where that word starts.
pub fn completion(before: &str) -> (usize, Completion) {
    let start = before.rfind(char::is_whitespace).map_or(0, |i| i + 1);
    let word = &before[start..];
    let previous: Vec<&str> = before[..start].split_whitespace().collect();
    let words = |all: &[&'static str]| Completion::Words(all.iter().copied().filter(|w| w.starts_with(word)).collect());
    let found = match previous.as_slice() {
        [] => Completion::Words(complete(word)),
        ["strategy"] => {
            let mut names = Strategy::ALL.map(Strategy::name).to_vec();
            names.push("next");
            words(&names)
        }
        ["mode"] => words(&["sample", "mean", "toggle"]),
        ["imagine"] => words(&["follow", "freeze", "off", "toggle", "toggle-freeze"]),
        ["load"] => Completion::Path(PathKind::Checkpoint),
        ["train"] => Completion::Path(PathKind::Scenario),
        // `eval 5` is a number of episodes; anything else a scenario.
        ["eval"] if word.parse::<usize>().is_err() => Completion::Path(PathKind::Scenario),
        _ => Completion::Nothing,
    };
    (start, found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_parse_into_commands() {
        assert_eq!(parse("delay 7").unwrap(), Some(Command::Delay(7)));
        assert_eq!(
            parse("  strategy latent  # a comment").unwrap(),
            Some(Command::Strategy(Strategy::Latent))
        );
        assert_eq!(parse("step").unwrap(), Some(Command::Step(1)));
        assert_eq!(parse("step 20").unwrap(), Some(Command::Step(20)));
        assert_eq!(parse("mode mean").unwrap(), Some(Command::Mode(ActMode::Mean)));
        assert_eq!(parse("mode toggle").unwrap(), Some(Command::ToggleMode));
        assert_eq!(parse("delay +1").unwrap(), Some(Command::DelayBy(1)));
        assert_eq!(parse("delay -3").unwrap(), Some(Command::DelayBy(-3)));
        assert!(parse("delay +-3").is_err());
        assert_eq!(parse("strategy next").unwrap(), Some(Command::NextStrategy));
        assert_eq!(
            parse("imagine toggle").unwrap(),
            Some(Command::ToggleImagine(ImagineMode::Follow))
        );
        assert_eq!(
            parse("imagine toggle-freeze").unwrap(),
            Some(Command::ToggleImagine(ImagineMode::Freeze))
        );
        assert_eq!(parse("reset 3").unwrap(), Some(Command::Reset(Some(3))));
        assert_eq!(parse("load runs/x").unwrap(), Some(Command::Load("runs/x".into())));
        assert_eq!(
            parse("imagine freeze").unwrap(),
            Some(Command::Imagine(ImagineMode::Freeze))
        );
        assert!(
            parse("imagine later")
                .unwrap_err()
                .to_string()
                .contains("follow, freeze, off, toggle or toggle-freeze")
        );
        assert_eq!(
            parse("eval scenarios/x.ron").unwrap(),
            Some(Command::EvalScenario("scenarios/x.ron".into()))
        );
        assert_eq!(
            parse("eval 4").unwrap(),
            Some(Command::Eval {
                episodes: Some(4),
                delays: None
            })
        );
        let c = crate::delay::DelaySpec::Constant;
        assert_eq!(
            parse("eval 5 at 0,4, 8").unwrap(),
            Some(Command::Eval {
                episodes: Some(5),
                delays: Some(vec![c(0), c(4), c(8)])
            })
        );
        assert_eq!(
            parse("eval at uniform:0-10").unwrap(),
            Some(Command::Eval {
                episodes: None,
                delays: Some(vec![crate::delay::DelaySpec::Uniform { min: 0, max: 10 }])
            })
        );
        assert!(
            parse("eval at")
                .unwrap_err()
                .to_string()
                .contains("takes a list of delays")
        );
        assert!(parse("eval at 4,4").unwrap_err().to_string().contains("named twice"));
        assert!(parse("eval x.ron at 4").is_err());
        assert_eq!(parse("").unwrap(), None);
        assert_eq!(parse("# only a comment").unwrap(), None);
    }

    #[test]
    fn counts_are_bounded_so_that_nothing_is_allocated_for_a_huge_one() {
        for line in [
            "run 4611686018427387904",
            "run 1000000000000000000",
            "eval 1000000000",
            "step 99999999999",
        ] {
            let e = parse(line).unwrap_err().to_string();
            assert!(
                e.contains("out of range") && e.contains("must be from 1 to"),
                "{line}: {e}"
            );
        }
        let e = parse("run 0").unwrap_err().to_string();
        assert!(e.contains("from 1 to 10000"), "{e}");
        assert_eq!(parse("run 10000").unwrap(), Some(Command::Run(10_000)));
    }

    #[test]
    fn bad_lines_say_what_was_expected() {
        let e = parse("delay seven").unwrap_err().to_string();
        assert!(
            e.contains("`seven` is not a delay") && e.contains("usage: delay D"),
            "{e}"
        );
        let e = parse("delay").unwrap_err().to_string();
        assert!(e.contains("delay takes 1 argument, got 0"), "{e}");
        let e = parse("strategy sideways").unwrap_err().to_string();
        assert!(e.contains("strategy:") && e.contains("sideways"), "{e}");
        let e = parse("stpe 3").unwrap_err().to_string();
        assert!(
            e.contains("unknown command `stpe`") && e.contains("did you mean `step`"),
            "{e}"
        );
        let e = parse("delay uniform:0-10").unwrap_err().to_string();
        assert!(e.contains("`eval at uniform:0-10` evaluates"), "{e}");
        let e = parse("delay 100000").unwrap_err().to_string();
        assert!(e.contains("exceeds the maximum delay"), "{e}");
    }

    #[test]
    fn completion_offers_the_commands_with_the_prefix() {
        assert_eq!(complete("st"), vec!["strategy", "step"]);
        assert_eq!(complete("q"), vec!["quit"]);
        assert!(complete("x").is_empty());
    }

    #[test]
    fn completion_offers_each_commands_arguments() {
        assert_eq!(completion("st"), (0, Completion::Words(vec!["strategy", "step"])));
        assert_eq!(completion("strategy la"), (9, Completion::Words(vec!["latent"])));
        assert_eq!(
            completion("strategy sac"),
            (9, Completion::Words(vec!["sac", "sac-augmented"]))
        );
        assert_eq!(completion("mode m"), (5, Completion::Words(vec!["mean"])));
        assert_eq!(
            completion("imagine f"),
            (8, Completion::Words(vec!["follow", "freeze"]))
        );
        assert_eq!(completion("load runs/"), (5, Completion::Path(PathKind::Checkpoint)));
        assert_eq!(completion("train scen"), (6, Completion::Path(PathKind::Scenario)));
        assert_eq!(completion("eval scenarios/"), (5, Completion::Path(PathKind::Scenario)));
        // A number of episodes and a second argument have nothing to offer.
        assert_eq!(completion("eval 5"), (5, Completion::Nothing));
        assert_eq!(completion("load a b"), (7, Completion::Nothing));
        assert_eq!(completion("delay "), (6, Completion::Nothing));
    }
}
