//! Bad ledger bytes — any bytes at all — give an error naming the line, never a panic: the
//! line parser, `verify`, `read_records` (what the daemon reads at start) and proof checking
//! are fed arbitrary bytes and mutations of genuine lines.

mod common;

use flat360::provenance::{keys, proof, read_records, record, verify, Ledger, Options};
use proptest::prelude::*;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A genuine signed ledger written through the library, with floats, escapes and non-ASCII
/// text in its bodies; its lines, and the folder it lives in.
fn genuine() -> &'static (tempfile::TempDir, Vec<Vec<u8>>) {
    static G: OnceLock<(tempfile::TempDir, Vec<Vec<u8>>)> = OnceLock::new();
    G.get_or_init(|| {
        let dir = common::tempdir();
        let key_path = dir.path().join("key");
        keys::generate(&key_path).unwrap();
        let path = dir.path().join("l.jsonl");
        let (mut l, _) = Ledger::open(&path, Some(keys::read_signing(&key_path).unwrap())).unwrap();
        l.set_checkpoint_every(3);
        for i in 0..6 {
            l.append_json(
                flat360::provenance::Kind::Frame,
                json!({ "index": i, "azimuth": -46.0 - i as f64 / 3.0, "r": [0.15829391283065575, -0.9945218953682733, 1e-7],
                        "note": "é € 😀 \u{2028} \"q\" \\ \t", "nested": { "b": [true, null], "a": u64::MAX } }),
            )
            .unwrap();
        }
        l.close().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let lines = bytes.split(|b| *b == b'\n').filter(|l| !l.is_empty()).map(<[u8]>::to_vec).collect();
        (dir, lines)
    })
}

fn opts() -> Options {
    Options { skip_files: true, ..Options::default() }
}

fn file_of(dir: &Path, name: &str, lines: &[Vec<u8>], newline_at_end: bool) -> PathBuf {
    let p = dir.join(name);
    let mut b = lines.join(&b'\n');
    if newline_at_end {
        b.push(b'\n');
    }
    std::fs::write(&p, b).unwrap();
    p
}

#[test]
fn the_genuine_ledger_verifies() {
    let (dir, lines) = genuine();
    let p = file_of(dir.path(), "genuine.jsonl", lines, true);
    let r = verify(&p, &opts(), None).unwrap();
    assert_eq!(r.records as usize, lines.len());
    for l in lines {
        assert_eq!(record::parse_bytes(l).unwrap().line.as_bytes(), &l[..]);
    }
}

/// Every multi-byte or structural character at every position of a start record, two more
/// records and a signed checkpoint.
#[test]
fn a_character_anywhere_in_a_record_is_an_error_naming_that_record() {
    let (dir, lines) = genuine();
    let p = dir.path().join("char.jsonl");
    let mut n = 0usize;
    for (i, l) in lines.iter().enumerate().filter(|(i, _)| [0, 1, 2, lines.len() - 1].contains(i)) {
        let text = std::str::from_utf8(l).unwrap();
        for cut in (0..text.len()).filter(|c| text.is_char_boundary(*c)) {
            let next = text[cut..].chars().next().map_or(0, char::len_utf8);
            for bad in ["é", "€", "😀", "\u{2028}", "\"", "\\", "\u{0}", "}", " ", "0"] {
                let changed = format!("{}{bad}{}", &text[..cut], &text[cut + next..]);
                if changed == text {
                    continue;
                }
                n += 1;
                // The parser rejects most; whatever it accepts, verify rejects (and every
                // fiftieth case goes through verify end to end).
                if record::parse_bytes(changed.as_bytes()).is_err() && !n.is_multiple_of(50) {
                    continue;
                }
                let mut all = lines.clone();
                all[i] = changed.into_bytes();
                std::fs::write(&p, all.iter().flat_map(|l| l.iter().copied().chain([b'\n'])).collect::<Vec<u8>>())
                    .unwrap();
                let e = verify(&p, &opts(), None).expect_err("accepted");
                assert!(e.to_string().contains(&format!("record {i}:")), "{e}");
            }
        }
    }
    assert!(n > 10_000, "{n}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn the_line_parser_takes_any_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        if let Ok(r) = record::parse_bytes(&bytes) {
            prop_assert_eq!(r.line.as_bytes(), &bytes[..]);
        }
    }

    #[test]
    fn mutated_genuine_lines_are_errors_naming_their_record(
        which in 0usize..64,
        at in 0usize..4096,
        delete in 0usize..4,
        insert in proptest::collection::vec(any::<u8>(), 0..6),
    ) {
        let (dir, lines) = genuine();
        let i = which % lines.len();
        let mut l = lines[i].clone();
        let at = at % (l.len() + 1);
        let end = (at + delete).min(l.len());
        l.splice(at..end, insert.iter().copied());
        prop_assume!(l != lines[i]);
        let _ = record::parse_bytes(&l);
        let mut all = lines.clone();
        all[i] = l.clone();
        let p = file_of(dir.path(), &format!("m{}.jsonl", std::process::id()), &all, true);
        let e = verify(&p, &opts(), None);
        prop_assert!(e.is_err(), "accepted a mutation of record {}", i);
        let msg = e.unwrap_err().to_string();
        // The mutated line, or a later one whose chain or checkpoint it broke — or, when
        // the mutation inserted a newline, a line it created.
        prop_assert!(msg.contains("record "), "{}", msg);
        let _ = read_records(&p);
        // A proof carrying the mutated line.
        let cp = String::from_utf8_lossy(lines.last().unwrap()).into_owned();
        let doc = json!({ "format": proof::FORMAT, "record": String::from_utf8_lossy(&l), "leaf_index": i,
                          "tree_size": lines.len() - 1, "root": "00", "audit_path": [], "checkpoint": cp });
        prop_assert!(proof::check(&doc, &[]).is_err());
    }

    #[test]
    fn files_of_arbitrary_lines_are_errors_not_panics(
        raw_lines in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..120), 0..6),
        newline_at_end in any::<bool>(),
    ) {
        let (dir, _) = genuine();
        let lines: Vec<Vec<u8>> = raw_lines.into_iter().map(|l| l.into_iter().filter(|b| *b != b'\n').collect()).collect();
        let p = file_of(dir.path(), &format!("a{}.jsonl", std::process::id()), &lines, newline_at_end);
        let empty = std::fs::metadata(&p).unwrap().len() == 0;
        let r = verify(&p, &opts(), None);
        prop_assert!(r.is_err() || empty, "accepted {:?}", lines);
        let _ = read_records(&p);
        let _ = proof::prove(&p, 0);
    }
}
