//! Turning ron's errors into messages that name the field and suggest the
//! closest valid name (`crate::names` finds it).

use ron::error::{Error as RonError, SpannedError};

use super::locate::{Node, Path, Seg, line_col, offset_of, skip_trivia};

pub use crate::names::{closest, did_you_mean, edit_distance};

fn backticked(names: &[&str]) -> String {
    names.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ")
}

/// The text of the token starting at byte `offset` (a string literal
/// whole), shortened for messages.
fn token_at(text: &str, offset: usize) -> String {
    let rest = text.get(offset..).unwrap_or("");
    let mut token = String::new();
    let mut chars = rest.chars();
    match chars.next() {
        None => return "the end of the file".into(),
        Some('"') => {
            token.push('"');
            let mut escaped = false;
            for c in chars {
                token.push(c);
                if c == '"' && !escaped {
                    break;
                }
                escaped = c == '\\' && !escaped;
            }
        }
        Some(c) if "([{".contains(c) => token.push(c),
        Some(c) => {
            token.push(c);
            for c in chars {
                if c.is_whitespace() || ",()[]{}:".contains(c) {
                    break;
                }
                token.push(c);
            }
        }
    }
    if token.chars().count() > 40 {
        token = token.chars().take(37).collect::<String>() + "...";
    }
    format!("`{token}`")
}

/// What a value at `path` is written like, for type errors.
fn hint(path: &Path) -> Option<String> {
    let element = matches!(path.0.last(), Some(Seg::Index(_)));
    let field = path.last_field()?;
    let list = |example: &str| Some(format!("`{field}` is a list such as {example}"));
    if !element {
        match field {
            "tasks" => return list("[\"gym/HalfCheetah-v4\"]"),
            "delays" => return list("[Constant(2), Constant(5)]"),
            "strategies" => return list("[Extended, Latent]"),
            "observability" => return list("[Full, VelocityMask(rho: 0.4)]"),
            "seeds" => return list("[1, 2, 3]"),
            "checkpoints" => return list("[\"runs/quickstart/0000-...\"]"),
            _ => {}
        }
    }
    let text = match field {
        "delays" | "delay" => {
            "a delay is Constant(D), Uniform(min: A, max: B), Weighted([(D, WEIGHT), ...]) or Histogram(\"FILE\")"
        }
        "observability" => "observability is Full or VelocityMask(rho: R) (optional: mode: Drop|Zero, seed: S)",
        "strategies" | "strategy" => "a strategy is Extended, Memoryless, Latent or Agnostic",
        "obs" => "obs is Proprio or Pixels(size: 64)",
        "mode" => "the evaluation mode is Sample or Mean",
        "tasks" | "task" => "a task is a string such as \"gym/HalfCheetah-v4\"; `delaylab env list` shows them",
        "seeds" | "seed" => "a seed is a whole number",
        "checkpoints" => "a checkpoint is a directory name in double quotes",
        "model" => "model is (preset: \"small\", ...)",
        "train" => "train is (env_steps: N, ...)",
        "eval" => "eval is (episodes: N, ...)",
        _ => return None,
    };
    Some(text.to_string())
}

/// ron's error as (line, column, message), the message naming the field
/// the error is in.
pub fn ron_problem(text: &str, tree: &Node, error: &SpannedError) -> (usize, usize, String) {
    let start = error.span.start;
    // ron's span starts where its cursor was, before any spaces.
    let mut offset = skip_trivia(text, offset_of(text, start.line, start.col));
    // An out-of-range integer's span starts after its sign.
    if matches!(error.code, RonError::IntegerOutOfBounds)
        && offset > 0
        && matches!(text.as_bytes().get(offset - 1), Some(b'-' | b'+'))
    {
        offset -= 1;
    }
    let path = tree.path_at(offset);
    let found = token_at(text, offset);
    let context = |path: &Path| {
        if path.is_root() {
            String::new()
        } else {
            format!(" in `{path}`")
        }
    };
    let typed = |what: &str| {
        let mut message = format!("wrong type{}: expected {what}, found {found}", context(&path));
        if let Some(h) = hint(&path) {
            message.push_str(&format!(" ({h})"));
        }
        message
    };
    let mut report_at = offset;
    let message = match &error.code {
        RonError::NoSuchStructField { expected, found, .. } => {
            let place = if path.is_root() {
                format!(" in {}(...)", top_kind(text))
            } else {
                context(&path)
            };
            format!(
                "unknown field `{found}`{place}{} (the fields here: {})",
                did_you_mean(found, expected),
                backticked(expected)
            )
        }
        RonError::NoSuchEnumVariant { expected, found, outer } => {
            if outer.as_deref() == Some("ScenarioFile") {
                format!(
                    "unknown scenario kind `{found}`{} (a scenario file is Train(...), Eval(...) or Study(...))",
                    did_you_mean(found, expected)
                )
            } else {
                let mut message = format!(
                    "unknown variant `{found}`{}{} (expected one of {})",
                    context(&path),
                    did_you_mean(found, expected),
                    backticked(expected)
                );
                if found.chars().next().is_some_and(|c| c.is_ascii_lowercase()) {
                    message.push_str("; variant names start with a capital letter");
                }
                message
            }
        }
        RonError::MissingStructField { field, .. } => {
            if path.is_root() {
                format!("missing field `{field}`: {}(...) needs it", top_kind(text))
            } else {
                format!("missing field `{field}`{}", context(&path))
            }
        }
        RonError::DuplicateStructField { field, .. } => {
            format!("field `{field}` is given twice{}", context(&path))
        }
        RonError::ExpectedInteger => typed("a whole number"),
        RonError::InvalidIntegerDigit { digit, .. } => {
            // Back to the number's start: `1e3`, not `e3`.
            let start = text[..offset]
                .rfind(|c: char| !(c.is_ascii_digit() || "_-+".contains(c)))
                .map_or(0, |i| i + 1);
            report_at = start;
            format!(
                "wrong type{}: expected a whole number (such as 1000 or 50_000), found {}: `{digit}` is not a digit \
                 (a whole number has no exponent or point: write 1e3 as 1000)",
                context(&tree.path_at(start)),
                token_at(text, start)
            )
        }
        RonError::ExpectedFloat => typed("a number"),
        RonError::ExpectedString | RonError::ExpectedStringEnd => typed("a string in double quotes"),
        RonError::ExpectedBoolean => typed("`true` or `false`"),
        RonError::ExpectedArray => typed("a list `[...]`"),
        RonError::ExpectedStructLike | RonError::ExpectedNamedStructLike(_) => match ident_before(text, offset) {
            Some((start, name)) => {
                report_at = start;
                let example = match name.as_str() {
                    "Pixels" => "Pixels(size: 64) or Pixels()",
                    "Constant" => "Constant(5)",
                    "Uniform" => "Uniform(min: 2, max: 8)",
                    "Weighted" => "Weighted([(2, 0.5), (5, 0.5)])",
                    "Histogram" => "Histogram(\"FILE\")",
                    "VelocityMask" => "VelocityMask(rho: 0.4)",
                    _ => "NAME(...)",
                };
                format!(
                    "`{name}`{} needs its value in parentheses: write {example}",
                    context(&path)
                )
            }
            None => typed("`(...)`"),
        },
        RonError::ExpectedUnit => typed("`()`"),
        RonError::ExpectedMap => typed("a map `{...}`"),
        RonError::ExpectedIdentifier if offset == first_value(text) => {
            "expected the scenario kind: a scenario file is Train(...), Eval(...) or Study(...)".to_string()
        }
        RonError::ExpectedIdentifier | RonError::SuggestRawIdentifier(_) | RonError::InvalidIdentifier(_) => {
            typed("a name (such as a variant name)")
        }
        RonError::IntegerOutOfBounds => {
            let mut message = format!(
                "{found} is out of range{}: expected a whole number from 0 up",
                context(&path)
            );
            if found.starts_with("`-") {
                message.push_str(" (negative numbers are not allowed here)");
            } else {
                message.push_str(" (this one is too large)");
            }
            message
        }
        RonError::ExpectedComma if text.get(offset..).is_some_and(|r| r.starts_with('.')) => {
            let number = number_before(text, offset);
            format!(
                "wrong type{}: expected a whole number, found the decimal `{number}`",
                context(&path)
            )
        }
        RonError::ExpectedComma => {
            format!("expected `,` or a closing bracket, found {found}")
        }
        RonError::ExpectedArrayEnd => format!("expected `,` or `]`, found {found}"),
        RonError::ExpectedStructLikeEnd | RonError::ExpectedOptionEnd => {
            format!("expected `,` or `)`, found {found}")
        }
        RonError::ExpectedMapColon => format!("expected `:` after the field name, found {found}"),
        RonError::TrailingCharacters => format!("unexpected text after the end of the scenario: {found}"),
        RonError::Eof if first_value(text) >= text.len() => {
            "the file has no scenario: expected Train(...), Eval(...) or Study(...)".to_string()
        }
        RonError::Eof => "unexpected end of the file (is a bracket or a string left open?)".to_string(),
        RonError::ExpectedDifferentStructName { found, .. } => {
            format!(
                "unexpected name `{found}`{}: write this value as `(...)`, without a name",
                context(&path)
            )
        }
        RonError::InvalidValueForType { expected, found } => {
            format!("wrong value{}: expected {expected}, found {found}", context(&path))
        }
        RonError::ExpectedDifferentLength { expected, found } => {
            format!(
                "wrong length{}: expected {expected}, found {found} elements",
                context(&path)
            )
        }
        RonError::ExceededRecursionLimit => "the values are nested too deeply".to_string(),
        other => {
            let text = other.to_string();
            let mut chars = text.chars();
            match chars.next() {
                Some(first) => first.to_lowercase().chain(chars).collect(),
                None => "malformed scenario".to_string(),
            }
        }
    };
    let (line, col) = line_col(text, report_at);
    (line, col, message)
}

/// The identifier that ends just before `offset` (skipping spaces), with
/// its offset.
fn ident_before(text: &str, offset: usize) -> Option<(usize, String)> {
    let before = text.get(..offset)?.trim_end();
    let start = before
        .char_indices()
        .rev()
        .take_while(|(_, c)| c.is_alphanumeric() || *c == '_')
        .last()
        .map(|(i, _)| i)?;
    let name = &before[start..];
    name.chars()
        .next()
        .is_some_and(|c| c.is_alphabetic())
        .then(|| (start, name.to_string()))
}

/// The scenario kind the file starts with (`Study`), or `the scenario`.
fn top_kind(text: &str) -> String {
    let start = first_value(text);
    let name: String = text
        .get(start..)
        .unwrap_or("")
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect();
    if name.is_empty() { "the scenario".into() } else { name }
}

/// The offset of the first value (after whitespace, comments and
/// attributes).
fn first_value(text: &str) -> usize {
    Node::parse(text).start
}

/// The number that ends at `offset` and goes on after it (`1.5` from the
/// `.`).
fn number_before(text: &str, offset: usize) -> String {
    let bytes = text.as_bytes();
    let mut start = offset.min(bytes.len());
    while start > 0 && (bytes[start - 1].is_ascii_digit() || bytes[start - 1] == b'_') {
        start -= 1;
    }
    let mut end = offset.min(bytes.len());
    while end < bytes.len() && (bytes[end].is_ascii_alphanumeric() || matches!(bytes[end], b'.' | b'_')) {
        end += 1;
    }
    text.get(start..end).unwrap_or("").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances() {
        assert_eq!(edit_distance("tasks", "tasks"), 0);
        assert_eq!(edit_distance("tasx", "tasks"), 2);
        assert_eq!(edit_distance("tass", "tasks"), 1);
        assert_eq!(edit_distance("Latent", "latent"), 0);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("é", "e"), 1);
    }

    #[test]
    fn suggestions() {
        assert_eq!(closest("tasx", ["tasks", "task", "seeds"]), vec!["task", "tasks"]);
        assert_eq!(closest("envsteps", ["env_steps", "envs"]), vec!["env_steps"]);
        assert!(closest("zzzzzz", ["tasks", "seeds"]).is_empty());
        assert_eq!(did_you_mean("sed", &["seed", "name"]), "; did you mean `seed`?");
        assert_eq!(did_you_mean("qqq", &["seed"]), "");
    }

    #[test]
    fn tokens() {
        assert_eq!(token_at("x: \"a b\", y", 3), "`\"a b\"`");
        assert_eq!(token_at("x: 12, y", 3), "`12`");
        assert_eq!(token_at("x", 5), "the end of the file");
        assert_eq!(number_before("a: 1.5)", 4), "1.5");
    }
}
