//! Damaged graph files: seeded random edits of the shipped graphs — bytes
//! flipped, lines deleted, duplicated or swapped, numbers replaced by extreme
//! or non-finite ones, quoted names swapped for other names in the file — each
//! parsed and validated as `rilievo run` would. Every mutant must either be a
//! valid graph that writes back to canonical text which parses to the same
//! graph, or give one error naming the file; a RON syntax error also gives
//! the line and column. Never a panic. `MUTANTS` (default 400 per graph)
//! sets the count.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use std::panic::{AssertUnwindSafe, catch_unwind};

use rilievo_synth::rng::SplitMix64;

use rilievo::graph::file;

const NUMBERS: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "inf",
    "-inf",
    "0x10",
    "99999999999999999999",
    "1.5",
    "2",
    "1000000",
];

/// Byte ranges `[start, end)` of tokens.
type Spans = Vec<(usize, usize)>;

/// Byte ranges of the quoted strings and of the numbers in `text`.
fn tokens(text: &str) -> (Spans, Spans) {
    let b = text.as_bytes();
    let (mut strings, mut numbers) = (Vec::new(), Vec::new());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'"' {
            let start = i;
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += 1 + usize::from(b[i] == b'\\');
            }
            strings.push((start, (i + 1).min(b.len())));
        } else if b[i].is_ascii_digit()
            || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit))
        {
            let start = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.' || b[i] == b'e') {
                i += 1;
            }
            numbers.push((start, i));
            continue;
        }
        i += 1;
    }
    (strings, numbers)
}

/// One random edit of `text` (valid UTF-8 out: byte edits stay ASCII).
fn mutate(text: &str, rng: &mut SplitMix64) -> String {
    let (strings, numbers) = tokens(text);
    let lines: Vec<&str> = text.lines().collect();
    match rng.below(7) {
        0 => {
            let (s, e) = numbers[rng.below(numbers.len())];
            let n = NUMBERS[rng.below(NUMBERS.len())];
            format!("{}{n}{}", &text[..s], &text[e..])
        }
        1 => {
            let (s, e) = strings[rng.below(strings.len())];
            let (s2, e2) = strings[rng.below(strings.len())];
            format!("{}{}{}", &text[..s], &text[s2..e2], &text[e..])
        }
        2 => {
            let k = rng.below(lines.len());
            let mut l = lines.clone();
            l.remove(k);
            l.join("\n")
        }
        3 => {
            let k = rng.below(lines.len());
            let mut l = lines.clone();
            l.insert(k, lines[rng.below(lines.len())]);
            l.join("\n")
        }
        4 => {
            let mut l = lines.clone();
            let (a, b) = (rng.below(l.len()), rng.below(l.len()));
            l.swap(a, b);
            l.join("\n")
        }
        5 => {
            let mut b = text.as_bytes().to_vec();
            let at = rng.below(b.len());
            b[at] = b" \n(){}[],:\"'.-0aZ_#/\\"[rng.below(21)];
            String::from_utf8(b).unwrap_or_else(|_| text.to_string())
        }
        _ => {
            let mut at = rng.below(text.len());
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            text[..at].to_string()
        }
    }
}

#[test]
fn damaged_graph_files_parse_and_validate_or_give_one_error_naming_the_file() {
    let mutants: usize = std::env::var("MUTANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(400);
    let dir = common::repo().join("graphs");
    let (mut valid, mut refused) = (0, 0);
    for name in ["tabitha.ron", "brightness.ron"] {
        let path = dir.join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        for i in 0..mutants {
            let seed = (i as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ name.len() as u64;
            let mut rng = SplitMix64::new(seed);
            let bad = mutate(&text, &mut rng);
            let got = catch_unwind(AssertUnwindSafe(|| {
                file::from_str(&bad, Some(&path), &dir).and_then(|g| g.validate().map(|()| g))
            }));
            match got {
                Err(_) => panic!("{name}: mutant of seed {seed:#x} panicked"),
                Ok(Ok(g)) => {
                    valid += 1;
                    let canonical = file::to_string(&g);
                    let again = file::from_str(&canonical, Some(&path), &dir)
                        .unwrap_or_else(|e| panic!("{name} seed {seed:#x}: canonical text: {e}"));
                    assert_eq!(again, g, "{name} seed {seed:#x}: canonical round trip");
                    assert_eq!(file::to_string(&again), canonical);
                }
                Ok(Err(e)) => {
                    refused += 1;
                    let msg = e.to_string();
                    assert!(
                        msg.starts_with(&path.display().to_string()),
                        "{name} seed {seed:#x}: the error does not name the file: {msg}"
                    );
                    if msg.contains("RON syntax") {
                        assert!(e.position.is_some(), "{name} seed {seed:#x}: {msg}");
                    }
                    assert!(
                        !msg.contains('\n'),
                        "{name} seed {seed:#x}: not one line: {msg}"
                    );
                }
            }
        }
    }
    eprintln!("{valid} mutants valid, {refused} refused");
    assert!(valid > 0 && refused > 0);
}
