//! "Did you mean" hints for misspelt names (stage keys, frames, joints, obstacles, functions),
//! by Levenshtein distance from `strsim`.

/// ` (did you mean 'x'?)` for the nearest candidate within a few edits of `word`, else "".
pub(crate) fn did_you_mean<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> String {
    let best = candidates
        .into_iter()
        .map(|c| (strsim::levenshtein(word, c), c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 3))
        .min_by_key(|(d, _)| *d);
    match best {
        Some((_, c)) => format!(" (did you mean '{c}'?)"),
        None => String::new(),
    }
}

/// The hint for an unknown name: `did_you_mean`, or else ` (known: a, b)` when there are between 1
/// and `max_listed` names to list, or else "".
pub(crate) fn hint_or_known(word: &str, known: &[String], max_listed: usize) -> String {
    let hint = did_you_mean(word, known.iter().map(|s| s.as_str()));
    if hint.is_empty() && !known.is_empty() && known.len() <= max_listed {
        format!(" (known: {})", known.join(", "))
    } else {
        hint
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions_find_near_misses_only() {
        let keys = ["duration", "timeout", "tasks"];
        assert_eq!(did_you_mean("duraton", keys), " (did you mean 'duration'?)");
        assert_eq!(did_you_mean("xyzzy", keys), "");
        let known = vec!["a/b".to_string(), "c/d".to_string()];
        assert_eq!(hint_or_known("zzzzzz", &known, 12), " (known: a/b, c/d)");
        assert_eq!(hint_or_known("zzzzzz", &known, 1), "");
        assert_eq!(hint_or_known("zzzzzz", &[], 12), "");
    }
}
