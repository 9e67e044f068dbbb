//! Suggestions for a name that is not known ("did you mean ...?"): the
//! edit distance behind them, shared by every layer that takes a name
//! (tasks, scenario fields, commands, learners).

/// Levenshtein distance over characters, ignoring ASCII case (a name that
/// differs only in case counts as distance 0, the best suggestion).
pub fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().map(|c| c.to_ascii_lowercase()).collect();
    let b: Vec<char> = b.chars().map(|c| c.to_ascii_lowercase()).collect();
    let mut previous: Vec<usize> = (0..=b.len()).collect();
    let mut current = vec![0; b.len() + 1];
    for (i, ca) in a.iter().enumerate() {
        current[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let substitute = previous[j] + usize::from(ca != cb);
            current[j + 1] = substitute.min(previous[j + 1] + 1).min(current[j] + 1);
        }
        std::mem::swap(&mut previous, &mut current);
    }
    previous[b.len()]
}

/// The candidates close enough to `word` to suggest, best first (at most
/// three). Close enough: within a third of the longer name, at least 2.
pub fn closest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Vec<&'a str> {
    let mut scored: Vec<(usize, &str)> = candidates
        .into_iter()
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, c)| *d <= (word.chars().count().max(c.chars().count()) / 3).max(2))
        .collect();
    scored.sort_by_key(|(d, _)| *d);
    scored.into_iter().take(3).map(|(_, c)| c).collect()
}

/// "; did you mean `x`?" or "; did you mean `x` or `y`?", or nothing.
pub fn did_you_mean(word: &str, candidates: &[&str]) -> String {
    match closest(word, candidates.iter().copied())[..] {
        [] => String::new(),
        [one] => format!("; did you mean `{one}`?"),
        [ref first @ .., last] => {
            let first: Vec<String> = first.iter().map(|c| format!("`{c}`")).collect();
            format!("; did you mean {} or `{last}`?", first.join(", "))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_closest_names_are_suggested_best_first() {
        assert_eq!(edit_distance("pendulm", "pendulum"), 1);
        assert_eq!(edit_distance("ABC", "abc"), 0);
        assert_eq!(
            closest("toy/pendulm", ["toy/pendulum", "toy/hardness-mdp"]),
            vec!["toy/pendulum"]
        );
        assert_eq!(did_you_mean("stpe", &["step", "show"]), "; did you mean `step`?");
        assert_eq!(did_you_mean("zzzz", &["step"]), "");
    }
}
