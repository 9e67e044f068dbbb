//! What the documentation says of the program, checked against the
//! program: the evaluation returns `checkpoints/README.md` quotes.

use crate::common::*;

/// A quoted evaluation: `MEAN +- SE at delay D`, with the row's episodes.
#[derive(Debug)]
struct Quoted {
    checkpoint: String,
    mean: f64,
    se: f64,
    delay: usize,
    episodes: usize,
}

/// Every `MEAN +- SE at delay D` of the table's rows, each row saying
/// `(N episodes, mean actions`.
fn quoted_returns(readme: &str) -> Vec<Quoted> {
    let mut out = Vec::new();
    for row in readme.lines().filter(|l| l.starts_with("| `")) {
        let checkpoint = row[3..].split('`').next().unwrap().trim_end_matches('/').to_string();
        let cell = row.trim_end_matches('|').rsplit('|').next().unwrap();
        let episodes: usize = cell
            .split(" episodes, mean actions")
            .next()
            .and_then(|s| s.rsplit('(').next())
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or_else(|| panic!("{row}: no `(N episodes, mean actions`"));
        let words: Vec<&str> = cell.split_whitespace().collect();
        for (i, w) in words.iter().enumerate() {
            if *w == "+-" && words.get(i + 2) == Some(&"at") && words.get(i + 3) == Some(&"delay") {
                out.push(Quoted {
                    checkpoint: checkpoint.clone(),
                    mean: words[i - 1].parse().unwrap(),
                    se: words[i + 1].parse().unwrap(),
                    delay: words[i + 4].trim_end_matches(',').parse().unwrap(),
                    episodes,
                });
            }
        }
    }
    out
}

/// The shipped checkpoints score what their README says (once the README
/// quoted 464.7 for a cartpole agent that scores about 800). The tolerance
/// is three of the quoted standard errors or 5 % of the figure, the larger:
/// another instruction set rounds the networks' sums otherwise and so
/// plays slightly other episodes.
#[test]
fn the_shipped_checkpoints_score_what_their_readme_quotes() {
    let readme = std::fs::read_to_string(repo("checkpoints/README.md")).unwrap();
    let quoted = quoted_returns(&readme);
    assert!(quoted.len() >= 3, "{quoted:?}");
    let tmp = tempfile::tempdir().unwrap();
    for q in quoted {
        let dir = repo(&format!("checkpoints/{}", q.checkpoint));
        let out_dir = tmp.path().join(&q.checkpoint).join(q.delay.to_string());
        stdout_of(&[
            "eval",
            "--checkpoint",
            dir.to_str().unwrap(),
            "--delay",
            &q.delay.to_string(),
            "--episodes",
            &q.episodes.to_string(),
            "--mode",
            "mean",
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        let results = delaylab::eval::read_results(&out_dir.join("eval.json")).unwrap();
        let measured = results[0].mean_return;
        assert!(
            (measured - q.mean).abs() <= (3.0 * q.se).max(0.05 * q.mean.abs()),
            "{}: the README quotes {} +- {} at delay {}; eval gives {measured:.1}",
            q.checkpoint,
            q.mean,
            q.se,
            q.delay
        );
    }
}
