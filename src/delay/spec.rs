//! How a delay is described: in scenario files (RON), on the command line,
//! and when the TUI changes it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::env::MaskMode;
use crate::input::InputError;

/// The largest delay delaylab accepts, in agent steps.
pub const MAX_DELAY: usize = 1000;

/// A delay distribution, in agent steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum DelaySpec {
    /// Every observation arrives `d` steps late.
    Constant(usize),
    /// A delay drawn per observation uniformly from `min..=max`.
    Uniform { min: usize, max: usize },
    /// A delay drawn per observation from the given values with the given
    /// (relative, non-negative) weights.
    Weighted(Vec<(usize, f64)>),
    /// An empirical histogram read from a file: one `delay count` (or
    /// `delay,count`) pair per line, `#` starts a comment.
    Histogram(PathBuf),
}

#[derive(Debug, thiserror::Error)]
pub enum DelaySpecError {
    #[error("delay {got} is out of range: at most {MAX_DELAY}")]
    TooLarge { got: usize },
    #[error("uniform delay range {min} to {max} is empty (min > max)")]
    EmptyRange { min: usize, max: usize },
    #[error("delay weights must be finite and non-negative, with a positive total; got {0:?}")]
    BadWeights(Vec<(usize, f64)>),
    #[error(
        "`{text}` is not a delay: expected D (constant), A-B (every delay from A to B), A-B/S (every S-th), \
         uniform:MIN-MAX, weights:D=W,D=W,..., hist:FILE, or a scenario's form such as Uniform(min: 0, max: 10)"
    )]
    Syntax { text: String },
    #[error("`{text}`: {message}")]
    List { text: String, message: String },
    #[error(transparent)]
    File(#[from] InputError),
}

impl DelaySpec {
    /// The largest delay the distribution can produce (for a histogram,
    /// after it has been read: see [`DelaySpec::load`]).
    pub fn max_delay(&self) -> usize {
        match self {
            DelaySpec::Constant(d) => *d,
            DelaySpec::Uniform { max, .. } => *max,
            DelaySpec::Weighted(w) => w.iter().filter(|(_, p)| *p > 0.0).map(|(d, _)| *d).max().unwrap_or(0),
            DelaySpec::Histogram(_) => MAX_DELAY,
        }
    }

    /// The smallest delay the distribution can produce (0 for a histogram
    /// not yet read).
    pub fn min_delay(&self) -> usize {
        match self {
            DelaySpec::Constant(d) => *d,
            DelaySpec::Uniform { min, .. } => *min,
            DelaySpec::Weighted(w) => w.iter().filter(|(_, p)| *p > 0.0).map(|(d, _)| *d).min().unwrap_or(0),
            DelaySpec::Histogram(_) => 0,
        }
    }

    /// Checks the values; a histogram is read and turned into `Weighted`.
    pub fn load(&self, base: &Path) -> Result<DelaySpec, DelaySpecError> {
        let spec = match self {
            DelaySpec::Histogram(path) => DelaySpec::Weighted(read_histogram(&base.join(path))?),
            other => other.clone(),
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Checks ranges and weights (not files).
    pub fn validate(&self) -> Result<(), DelaySpecError> {
        match self {
            DelaySpec::Constant(d) if *d > MAX_DELAY => Err(DelaySpecError::TooLarge { got: *d }),
            DelaySpec::Uniform { min, max } if min > max => Err(DelaySpecError::EmptyRange { min: *min, max: *max }),
            DelaySpec::Uniform { max, .. } if *max > MAX_DELAY => Err(DelaySpecError::TooLarge { got: *max }),
            DelaySpec::Weighted(w) => {
                let bad = w.is_empty()
                    || w.iter().any(|(_, p)| !p.is_finite() || *p < 0.0)
                    || !(w.iter().map(|(_, p)| p).sum::<f64>() > 0.0
                        && w.iter().map(|(_, p)| p).sum::<f64>().is_finite());
                if bad {
                    return Err(DelaySpecError::BadWeights(w.clone()));
                }
                match w.iter().map(|(d, _)| *d).max() {
                    Some(d) if d > MAX_DELAY => Err(DelaySpecError::TooLarge { got: d }),
                    _ => Ok(()),
                }
            }
            _ => Ok(()),
        }
    }

    /// Parses the command-line form: `D`, `uniform:MIN-MAX`,
    /// `weights:D=W,D=W,...` or `hist:FILE`.
    pub fn parse_cli(text: &str) -> Result<DelaySpec, DelaySpecError> {
        let syntax = || DelaySpecError::Syntax { text: text.to_string() };
        let number = |s: &str| s.trim().parse::<usize>().map_err(|_| syntax());
        let spec = if let Some(range) = text.strip_prefix("uniform:") {
            let (min, max) = range.split_once('-').ok_or_else(syntax)?;
            DelaySpec::Uniform {
                min: number(min)?,
                max: number(max)?,
            }
        } else if let Some(list) = text.strip_prefix("weights:") {
            let pairs = list
                .split(',')
                .map(|pair| {
                    let (d, w) = pair.split_once('=').ok_or_else(syntax)?;
                    Ok((number(d)?, w.trim().parse::<f64>().map_err(|_| syntax())?))
                })
                .collect::<Result<Vec<_>, DelaySpecError>>()?;
            DelaySpec::Weighted(pairs)
        } else if let Some(path) = text.strip_prefix("hist:") {
            DelaySpec::Histogram(PathBuf::from(path))
        } else {
            DelaySpec::Constant(number(text)?)
        };
        if !matches!(spec, DelaySpec::Histogram(_)) {
            spec.validate()?;
        }
        Ok(spec)
    }
}

impl DelaySpec {
    /// A short label, as tables, figures and file names' readers see it:
    /// `5`, `uniform 2-8`, `weighted 2-5`, `hist FILE`.
    pub fn label(&self) -> String {
        match self {
            DelaySpec::Constant(d) => d.to_string(),
            DelaySpec::Uniform { min, max } => format!("uniform {min}-{max}"),
            DelaySpec::Weighted(pairs) => {
                let min = pairs.iter().map(|(d, _)| *d).min().unwrap_or(0);
                let max = pairs.iter().map(|(d, _)| *d).max().unwrap_or(0);
                format!("weighted {min}-{max}")
            }
            DelaySpec::Histogram(path) => format!("hist {}", path.display()),
        }
    }
}

/// A label written by an older delaylab (`uniform 2..=8`, Rust's range
/// syntax) as [`DelaySpec::label`] writes it now (`uniform 2-8`), so that
/// evaluations recorded before and after compare.
pub fn modern_label(label: &str) -> String {
    label.replace("..=", "-")
}

/// The most delays one list on the command line may name (every delay
/// from 0 to [`MAX_DELAY`]).
pub const MAX_DELAY_LIST: usize = MAX_DELAY + 1;

impl DelaySpec {
    /// Parses a list of delays as the command line, the REPL and the TUI
    /// take them: items separated by commas, each a constant `D`, a range
    /// `A-B` (every constant delay from A to B) or `A-B/S` (from A to B in
    /// steps of S), a random delay in the command-line form
    /// (`uniform:MIN-MAX`, `weights:D=W,D=W,...`, `hist:FILE`), or the
    /// scenario's form (`Constant(5)`, `Uniform(min: 0, max: 10)`,
    /// `Weighted([(2, 1.0), (8, 3.0)])`, `Histogram("FILE")`). A delay named
    /// twice is refused, as in a scenario's axis.
    pub fn parse_list(text: &str) -> Result<Vec<DelaySpec>, DelaySpecError> {
        let list_error = |message: String| DelaySpecError::List {
            text: text.to_string(),
            message,
        };
        let mut items: Vec<String> = Vec::new();
        let (mut depth, mut current) = (0i32, String::new());
        for c in text.chars() {
            match c {
                '(' | '[' => depth += 1,
                ')' | ']' => depth -= 1,
                _ => {}
            }
            if c == ',' && depth == 0 {
                items.push(std::mem::take(&mut current));
            } else {
                current.push(c);
            }
        }
        items.push(current);
        // `weights:2=1,8=3` goes on past its commas.
        let mut merged: Vec<String> = Vec::new();
        for item in items {
            let pair = item.contains('=') && !item.contains(':') && !item.contains('(');
            match merged.last_mut() {
                Some(last) if pair && last.trim_start().starts_with("weights:") => {
                    last.push(',');
                    last.push_str(&item);
                }
                _ => merged.push(item),
            }
        }
        let mut out: Vec<DelaySpec> = Vec::new();
        for item in merged {
            let item = item.trim();
            if item.is_empty() {
                return Err(list_error("an empty item (two commas, or one at an end)".into()));
            }
            for spec in parse_item(item)? {
                if out.contains(&spec) {
                    return Err(list_error(format!("{} is named twice", spec.label())));
                }
                out.push(spec);
                if out.len() > MAX_DELAY_LIST {
                    return Err(list_error(format!("more than {MAX_DELAY_LIST} delays")));
                }
            }
        }
        Ok(out)
    }

    /// Parses exactly one delay in any of [`DelaySpec::parse_list`]'s forms
    /// (a range or a list is refused: one delay is wanted here).
    pub fn parse_one(text: &str) -> Result<DelaySpec, DelaySpecError> {
        let mut list = DelaySpec::parse_list(text)?;
        if list.len() != 1 {
            return Err(DelaySpecError::List {
                text: text.to_string(),
                message: format!("names {} delays; one is wanted here", list.len()),
            });
        }
        Ok(list.remove(0))
    }
}

/// One item of a list: one delay, or a range's constant delays.
fn parse_item(item: &str) -> Result<Vec<DelaySpec>, DelaySpecError> {
    let syntax = || DelaySpecError::Syntax { text: item.to_string() };
    if item.starts_with(|c: char| c.is_ascii_uppercase()) {
        let spec: DelaySpec = ron::from_str(item).map_err(|e| DelaySpecError::List {
            text: item.to_string(),
            message: format!("not a scenario delay: {}", e.code),
        })?;
        if !matches!(spec, DelaySpec::Histogram(_)) {
            spec.validate()?;
        }
        return Ok(vec![spec]);
    }
    if item.contains(':') {
        return Ok(vec![DelaySpec::parse_cli(item)?]);
    }
    let Some((from, rest)) = item.split_once('-') else {
        return Ok(vec![DelaySpec::parse_cli(item)?]);
    };
    let (to, step) = rest.split_once('/').unwrap_or((rest, "1"));
    let number = |s: &str| s.trim().parse::<usize>().map_err(|_| syntax());
    let (from, to, step) = (number(from)?, number(to)?, number(step)?);
    if step == 0 || from > to {
        return Err(DelaySpecError::List {
            text: item.to_string(),
            message: if step == 0 {
                "a range's step must be at least 1".into()
            } else {
                format!("the range is empty ({from} is above {to})")
            },
        });
    }
    if to > MAX_DELAY {
        return Err(DelaySpecError::TooLarge { got: to });
    }
    Ok((from..=to).step_by(step).map(DelaySpec::Constant).collect())
}

/// Reads `delay count` pairs, one per line.
pub fn read_histogram(path: &Path) -> Result<Vec<(usize, f64)>, InputError> {
    let whole = |message: String| InputError {
        path: path.to_path_buf(),
        line: None,
        column: None,
        message,
    };
    let meta = std::fs::metadata(path).map_err(|e| whole(format!("cannot read: {e}")))?;
    if !meta.is_file() {
        return Err(whole("not a file".into()));
    }
    if meta.len() > MAX_HISTOGRAM_BYTES {
        return Err(whole(format!(
            "the file is {} bytes; a histogram has at most {MAX_HISTOGRAM_BYTES}",
            meta.len()
        )));
    }
    let text = crate::input::read_regular(path, MAX_HISTOGRAM_BYTES).map_err(|e| whole(format!("cannot read: {e}")))?;
    let mut pairs = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let content = line.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let fields: Vec<&str> = content
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let error = |message: String| InputError {
            path: path.to_path_buf(),
            line: Some(i + 1),
            column: None,
            message,
        };
        // The file's content is quoted only once it has shown itself a
        // histogram (a line read): a path that names some other file
        // (`Histogram("../../etc/shadow")`) gets no line of it echoed.
        let looks_like_one = !pairs.is_empty();
        let quoted = |text: &str, what: &str| {
            if looks_like_one {
                format!("`{}` is not {what}", prefix(text))
            } else {
                format!("this is not {what}, so the file does not look like a histogram (nothing of it is quoted)")
            }
        };
        let [delay, count] = fields[..] else {
            return Err(error(if looks_like_one {
                format!("expected `delay count`, got `{}`", prefix(content))
            } else {
                "expected `delay count` lines; the file does not look like a histogram (nothing of it is quoted)".into()
            }));
        };
        let delay: usize = delay
            .parse()
            .map_err(|_| error(quoted(delay, "a delay (a whole number of steps)")))?;
        let count: f64 = count.parse().map_err(|_| error(quoted(count, "a count")))?;
        if !count.is_finite() || count < 0.0 {
            return Err(error(format!("count {count} must be finite and non-negative")));
        }
        pairs.push((delay, count));
    }
    if pairs.is_empty() || pairs.iter().all(|(_, c)| *c == 0.0) {
        return Err(whole(
            "the histogram is empty: expected `delay count` lines with a positive total".into(),
        ));
    }
    let total: f64 = pairs.iter().map(|(_, c)| c).sum();
    if !total.is_finite() {
        return Err(whole(
            "the counts add up to more than a float can hold: scale them down (only their ratios matter)".into(),
        ));
    }
    Ok(pairs)
}

/// The largest histogram file read (16 MiB: a million lines and more).
pub const MAX_HISTOGRAM_BYTES: u64 = 16 << 20;

/// At most the first 40 characters of `text`, for messages that quote
/// input (which may be anything, of any length).
fn prefix(text: &str) -> String {
    const SHOWN: usize = 40;
    match text.char_indices().nth(SHOWN) {
        Some((end, _)) => format!("{}...", &text[..end]),
        None => text.to_string(),
    }
}

/// Which observations the agent gets (before any delay).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Observability {
    /// The task's whole observation.
    Full,
    /// A fraction `rho` of the velocity components removed, chosen by a
    /// permutation seeded with `seed`; `mode` drops them or zeroes them.
    VelocityMask {
        rho: f64,
        #[serde(default)]
        mode: MaskMode,
        #[serde(default)]
        seed: u64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_no_histogram_has_nothing_of_it_quoted() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("shadow");
        std::fs::write(&path, "root:$6$secret:19000:0:99999:7:::\n").unwrap();
        let e = read_histogram(&path).unwrap_err().to_string();
        assert!(!e.contains("secret") && !e.contains("root"), "{e}");
        assert!(e.contains("does not look like a histogram"), "{e}");
        // After a good line, a bad one is quoted (a prefix of it).
        std::fs::write(&path, "2 3\n5 lots\n").unwrap();
        assert!(
            read_histogram(&path)
                .unwrap_err()
                .to_string()
                .contains("`lots` is not a count")
        );
    }

    #[test]
    fn lists_take_constants_ranges_and_random_delays_in_both_forms() {
        let c = DelaySpec::Constant;
        assert_eq!(DelaySpec::parse_list("0,4,8").unwrap(), [c(0), c(4), c(8)]);
        assert_eq!(DelaySpec::parse_list("2-5").unwrap(), [c(2), c(3), c(4), c(5)]);
        assert_eq!(
            DelaySpec::parse_list("0-20/5").unwrap(),
            [c(0), c(5), c(10), c(15), c(20)]
        );
        let uniform = DelaySpec::Uniform { min: 0, max: 10 };
        assert_eq!(
            DelaySpec::parse_list("1, uniform:0-10").unwrap(),
            [c(1), uniform.clone()]
        );
        assert_eq!(
            DelaySpec::parse_list("Uniform(min: 0, max: 10),Constant(3)").unwrap(),
            [uniform.clone(), c(3)]
        );
        assert_eq!(
            DelaySpec::parse_list("weights:2=1,8=3,5").unwrap(),
            [DelaySpec::Weighted(vec![(2, 1.0), (8, 3.0)]), c(5)]
        );
        assert_eq!(
            DelaySpec::parse_list("Weighted([(2, 1.0), (8, 3.0)])").unwrap(),
            [DelaySpec::Weighted(vec![(2, 1.0), (8, 3.0)])]
        );
        assert_eq!(DelaySpec::parse_one("uniform:0-10").unwrap(), uniform);
    }

    #[test]
    fn bad_lists_say_what_is_wrong() {
        let e = |t: &str| DelaySpec::parse_list(t).unwrap_err().to_string();
        assert!(e("0,,4").contains("an empty item"), "{}", e("0,,4"));
        assert!(e("0,4,4").contains("4 is named twice"), "{}", e("0,4,4"));
        assert!(e("2-5,3").contains("3 is named twice"));
        assert!(e("8-2").contains("the range is empty"), "{}", e("8-2"));
        assert!(e("0-8/0").contains("step must be at least 1"));
        assert!(e("0-2000").contains("at most 1000"), "{}", e("0-2000"));
        assert!(e("seven").contains("`seven` is not a delay"), "{}", e("seven"));
        assert!(
            e("Uniform(min: 0)").contains("not a scenario delay"),
            "{}",
            e("Uniform(min: 0)")
        );
        assert!(
            e("Uniform(min: 5, max: 1)").contains("empty"),
            "{}",
            e("Uniform(min: 5, max: 1)")
        );
        let one = DelaySpec::parse_one("0,4").unwrap_err().to_string();
        assert!(one.contains("names 2 delays; one is wanted here"), "{one}");
    }

    #[test]
    fn a_histogram_quotes_only_a_prefix_of_a_bad_line_and_has_a_size_limit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("h.txt");
        std::fs::write(&path, format!("1 2\n{}\n", "x".repeat(100_000))).unwrap();
        let err = read_histogram(&path).unwrap_err().to_string();
        assert!(err.contains(":2") && err.contains("xxx..."), "{err}");
        assert!(err.len() < 300, "{} bytes: {}", err.len(), &err[..200]);
        // Larger than any histogram: refused before it is read.
        let file = std::fs::File::create(&path).unwrap();
        file.set_len(MAX_HISTOGRAM_BYTES + 1).unwrap();
        let err = read_histogram(&path).unwrap_err().to_string();
        assert!(err.contains("a histogram has at most"), "{err}");
        // Counts whose total overflows.
        std::fs::write(&path, "2 1e308\n5 1e308\n").unwrap();
        let err = read_histogram(&path).unwrap_err().to_string();
        assert!(err.contains("scale them down"), "{err}");
        assert!(DelaySpec::Weighted(vec![(2, 1e308), (5, 1e308)]).validate().is_err());
    }
}
