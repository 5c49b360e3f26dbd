//! The trust model of SPEC §5 against a forger who can write the ledger file: without a key
//! `verify` proves integrity only and says so; with trusted keys every checkpoint must be
//! signed by one (or by a key a signed rotation introduced) and every record covered by such a
//! checkpoint. The independent verifier (scripts/verify_ledger.py) must reach the same verdict
//! in every case.

mod common;

use common::forge::{self, raw, Raw};
use common::{run, run_ok, tempdir};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

struct Case {
    dir: tempfile::TempDir,
    ledger: PathBuf,
    key: PathBuf,
    pubkey: String,
    input: PathBuf,
    outputs: Vec<PathBuf>,
}

impl Case {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

/// Flattens `input` into `out` with the ledger and key given.
fn flatten(input: &Path, out: &Path, az: &str, ledger: &Path, key: Option<&Path>) {
    let mut a = vec![
        "flatten".to_string(),
        input.display().to_string(),
        "-o".into(),
        out.display().to_string(),
        "--azimuth".into(),
        az.into(),
        "--size".into(),
        "96x64".into(),
        "--ledger".into(),
        ledger.display().to_string(),
    ];
    if let Some(k) = key {
        a.extend(["--signing-key".into(), k.display().to_string()]);
    }
    run_ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
}

/// Two signed flatten runs into one ledger (12 records: two sessions of start, input, frame,
/// output, stop, checkpoint).
fn case() -> Case {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", p("key").to_str().unwrap()]);
    run_ok(&["synth", "-o", p("eq.png").to_str().unwrap(), "--size", "256x128", "--supersample", "1"]);
    let mut outputs = Vec::new();
    for (name, az) in [("a.png", "0"), ("b.png", "120")] {
        flatten(&p("eq.png"), &p(name), az, &p("ledger.jsonl"), Some(&p("key")));
        outputs.push(p(name));
    }
    let pubkey = format!("{}.pub", p("key").display());
    Case { ledger: p("ledger.jsonl"), key: p("key"), pubkey, input: p("eq.png"), outputs, dir }
}

fn verify(ledger: &Path, extra: &[&str]) -> Output {
    let mut a = vec!["verify", ledger.to_str().unwrap()];
    a.extend_from_slice(extra);
    run(&a)
}

/// Runs `verify` expecting success; returns stdout.
fn verify_ok(ledger: &Path, extra: &[&str]) -> String {
    let out = verify(ledger, extra);
    assert!(
        out.status.success(),
        "verify {extra:?} should pass: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `verify` expecting a one-line error that contains `expect`.
fn verify_fails(ledger: &Path, extra: &[&str], expect: &str) {
    let out = verify(ledger, extra);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "verify {extra:?} should fail ({expect}); stdout {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_eq!(out.status.code(), Some(1), "not an orderly error: {err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(expect), "{err:?} does not mention {expect:?}");
}

/// The independent verifier with the same options.
fn python(ledger: &Path, extra: &[&str]) -> Output {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py");
    Command::new("/usr/bin/python3").arg(script).arg(ledger).args(extra).output().expect("python3")
}

fn python_agrees(ledger: &Path, extra: &[&str], ok: bool) {
    let py = python(ledger, extra);
    assert_eq!(
        py.status.success(),
        ok,
        "independent verifier {extra:?} disagrees: {}{}",
        String::from_utf8_lossy(&py.stdout),
        String::from_utf8_lossy(&py.stderr)
    );
}

fn last_line(s: &str) -> &str {
    s.lines().last().unwrap_or("")
}

fn seq_of_last(lines: &[String], kind: &str) -> usize {
    lines.iter().rposition(|l| l.contains(&format!("\"kind\":\"{kind}\""))).unwrap()
}

/// A start body announcing `key` (or no key).
fn announce(r: &mut Raw, key: Option<&ed25519_dalek::SigningKey>) {
    forge::edit_body(r, |b| {
        b["key_fingerprint"] = key.map(|k| json!(forge::fingerprint(k))).unwrap_or(json!(null));
        b["public_key"] = key.map(|k| json!(hex::encode(k.verifying_key().to_bytes()))).unwrap_or(json!(null));
    });
}

#[test]
fn stripped_and_resealed_signatures_are_not_authentic() {
    let c = case();
    let mut recs = forge::split(&forge::lines(&c.ledger));
    for r in recs.iter_mut().filter(|r| r.kind == "start") {
        announce(r, None);
    }
    let t = c.path("stripped.jsonl");
    forge::write_lines(&t, &forge::reseal(&recs, None));
    assert!(!std::fs::read_to_string(&t).unwrap().contains("\"sig\""));

    // With the trusted key the first (now unsigned) checkpoint is named.
    verify_fails(&t, &["--public-key", &c.pubkey], "record 5: checkpoint is not signed");
    python_agrees(&t, &["--public-key", &c.pubkey], false);
    // Without a key the ledger is consistent, and verify says that is all it shows.
    let out = verify_ok(&t, &[]);
    assert!(last_line(&out).starts_with("integrity only: no trusted key given; authenticity not checked"), "{out}");
    python_agrees(&t, &[], true);
    // The genuine ledger is authentic, and says so.
    let out = verify_ok(&c.ledger, &["--public-key", &c.pubkey]);
    assert!(last_line(&out).starts_with("authentic:"), "{out}");
    python_agrees(&c.ledger, &["--public-key", &c.pubkey], true);
}

#[test]
fn records_after_the_last_signed_checkpoint_are_an_open_tail() {
    let c = case();
    let genuine = forge::lines(&c.ledger);
    let kept = c.path("kept-checkpoint.jsonl");
    std::fs::write(&kept, format!("{}\n", genuine.last().unwrap())).unwrap();
    let forged = raw("error", json!({ "command": "flatten", "error": "forged", "input": "x" }));
    let t = c.path("tail.jsonl");
    forge::write_lines(&t, &forge::extend(&genuine, std::slice::from_ref(&forged), None));
    let n = genuine.len();

    let uncovered = format!("record {n}: not covered by a checkpoint signed by a trusted key");
    verify_fails(&t, &["--public-key", &c.pubkey], &uncovered);
    verify_fails(&t, &["--public-key", &c.pubkey, "--checkpoint", kept.to_str().unwrap()], &uncovered);
    python_agrees(&t, &["--public-key", &c.pubkey], false);
    python_agrees(&t, &["--public-key", &c.pubkey, "--checkpoint", kept.to_str().unwrap()], false);
    // A ledger still being written: accepted on request, with the uncovered records counted.
    let out = verify_ok(&t, &["--public-key", &c.pubkey, "--allow-open-tail"]);
    assert!(last_line(&out).contains("1 record after the last signed checkpoint is not covered"), "{out}");
    python_agrees(&t, &["--public-key", &c.pubkey, "--allow-open-tail"], true);
    // Integrity alone cannot tell.
    verify_ok(&t, &[]);
    verify_ok(&t, &["--checkpoint", kept.to_str().unwrap()]);

    // Sealing the tail with an unsigned checkpoint, or one signed by the forger's key, does
    // not help.
    let ckp = raw("checkpoint", json!({}));
    forge::write_lines(&t, &forge::extend(&genuine, &[forged.clone(), ckp.clone()], None));
    verify_fails(&t, &["--public-key", &c.pubkey], &format!("record {}: checkpoint is not signed", n + 1));
    python_agrees(&t, &["--public-key", &c.pubkey], false);
    let mine = forge::forger_key(7);
    let mut start = raw("start", json!({ "pid": 1 }));
    announce(&mut start, Some(&mine));
    forge::write_lines(&t, &forge::extend(&genuine, &[start, forged, ckp], Some(&mine)));
    verify_fails(
        &t,
        &["--public-key", &c.pubkey],
        &format!("record {}: checkpoint signed by key {}, which is not trusted", n + 2, forge::fingerprint(&mine)),
    );
    python_agrees(&t, &["--public-key", &c.pubkey], false);
    verify_ok(&t, &[]);
    python_agrees(&t, &[], true);
}

#[test]
fn a_forged_recovery_record_cannot_excuse_a_deleted_output() {
    let c = case();
    let genuine = forge::lines(&c.ledger);
    let n = genuine.len();
    let lost = c.outputs[0].to_str().unwrap();
    let recovery = raw(
        "recovery",
        json!({ "completed_outputs": [], "lost_outputs": [lost], "truncated_bytes": 0, "unclean_shutdown": true }),
    );
    let t = c.path("recovered.jsonl");
    forge::write_lines(&t, &forge::extend(&genuine, std::slice::from_ref(&recovery), None));
    std::fs::remove_file(&c.outputs[0]).unwrap();

    // flat360 writes a recovery record only after an unclean end: this one is caught with or
    // without a key.
    let clean = format!("record {n}: a recovery record after a clean stop");
    verify_fails(&t, &[], &clean);
    python_agrees(&t, &[], false);
    verify_fails(&t, &["--public-key", &c.pubkey, "--allow-open-tail"], &clean);
    python_agrees(&t, &["--public-key", &c.pubkey, "--allow-open-tail"], false);

    // A forger who first fakes an unfinished session passes integrity checks (nothing signs
    // them), never the trusted key.
    let fake = [raw("start", json!({ "pid": 1 })), raw("error", json!({ "error": "x" })), recovery];
    forge::write_lines(&t, &forge::extend(&genuine, &fake, None));
    verify_ok(&t, &[]);
    python_agrees(&t, &[], true);
    verify_fails(&t, &["--public-key", &c.pubkey], &format!("record {n}: not covered"));
    python_agrees(&t, &["--public-key", &c.pubkey], false);
    // Even when an open tail is allowed, an uncovered claim excuses nothing.
    verify_fails(&t, &["--public-key", &c.pubkey, "--allow-open-tail"], &format!("output {lost}"));
    python_agrees(&t, &["--public-key", &c.pubkey, "--allow-open-tail"], false);
}

#[test]
fn without_a_key_a_genuine_key_change_is_accepted_and_with_keys_it_must_be_trusted() {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", p("k1").to_str().unwrap()]);
    run_ok(&["keygen", p("k2").to_str().unwrap()]);
    run_ok(&["synth", "-o", p("eq.png").to_str().unwrap(), "--size", "256x128", "--supersample", "1"]);
    flatten(&p("eq.png"), &p("a.png"), "0", &p("l.jsonl"), Some(&p("k1")));
    flatten(&p("eq.png"), &p("b.png"), "90", &p("l.jsonl"), Some(&p("k2")));
    let ledger = p("l.jsonl");
    let (k1, k2) = (format!("{}.pub", p("k1").display()), format!("{}.pub", p("k2").display()));

    // No key was given, so no key can be "another than the one given".
    let out = verify_ok(&ledger, &[]);
    assert!(last_line(&out).starts_with("integrity only"), "{out}");
    python_agrees(&ledger, &[], true);
    let second = seq_of_last(&forge::lines(&ledger), "checkpoint");
    let fp2 = forge::fingerprint(&forge::read_key(&p("k2")));
    verify_fails(&ledger, &["--public-key", &k1], &format!("record {second}: checkpoint signed by key {fp2}"));
    python_agrees(&ledger, &["--public-key", &k1], false);
    // Both keys trusted, on the command line or in a trust file.
    verify_ok(&ledger, &["--public-key", &k1, "--public-key", &k2]);
    python_agrees(&ledger, &["--public-key", &k1, "--public-key", &k2], true);
    let trust = p("trusted-keys.txt");
    let text = format!(
        "# keys of the lab\n{}  lab key 2025\n\n{} lab key 2026\n",
        std::fs::read_to_string(&k1).unwrap().trim(),
        std::fs::read_to_string(&k2).unwrap().trim()
    );
    std::fs::write(&trust, text).unwrap();
    let out = verify_ok(&ledger, &["--trust", trust.to_str().unwrap()]);
    assert!(last_line(&out).starts_with("authentic:"), "{out}");
    python_agrees(&ledger, &["--trust", trust.to_str().unwrap()], true);
}

#[test]
fn a_rotated_key_is_trusted_through_the_rotation_record_its_predecessor_signed() {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", p("k1").to_str().unwrap()]);
    let out = run_ok(&["keygen", "--rotate", p("k1").to_str().unwrap(), p("k2").to_str().unwrap()]);
    assert!(p("k2.rotation").exists(), "{}", String::from_utf8_lossy(&out.stdout));
    run_ok(&["keygen", "--rotate", p("k2").to_str().unwrap(), p("k3").to_str().unwrap()]);
    run_ok(&["synth", "-o", p("eq.png").to_str().unwrap(), "--size", "256x128", "--supersample", "1"]);
    let ledger = p("l.jsonl");
    flatten(&p("eq.png"), &p("a.png"), "0", &ledger, Some(&p("k1")));
    // The writer holds only the new key; the old key's endorsement came with it (k3.rotation
    // carries k1 → k2 and k2 → k3).
    flatten(&p("eq.png"), &p("b.png"), "90", &ledger, Some(&p("k3")));
    flatten(&p("eq.png"), &p("c.png"), "180", &ledger, Some(&p("k3")));
    let text = std::fs::read_to_string(&ledger).unwrap();
    assert_eq!(text.matches("\"kind\":\"rotation\"").count(), 2, "{text}");
    let k1 = format!("{}.pub", p("k1").display());
    let out = verify_ok(&ledger, &["--public-key", &k1]);
    assert!(last_line(&out).starts_with("authentic:"), "{out}");
    python_agrees(&ledger, &["--public-key", &k1], true);
    // Trust does not run backwards: the newest key alone does not vouch for the old records.
    let k3 = format!("{}.pub", p("k3").display());
    let fp1 = forge::fingerprint(&forge::read_key(&p("k1")));
    verify_fails(&ledger, &["--public-key", &k3], &format!("checkpoint signed by key {fp1}, which is not trusted"));
    python_agrees(&ledger, &["--public-key", &k3], false);
    // Without a key the rotations are checked for consistency, and the ledger verifies.
    verify_ok(&ledger, &[]);
    python_agrees(&ledger, &[], true);
    // Proofs of records signed after a rotation carry the rotations and check with k1.
    let n = seq_of_last(&forge::lines(&ledger), "output");
    let proof = run_ok(&["ledger", "prove", ledger.to_str().unwrap(), "--record", &n.to_string()]);
    std::fs::write(p("proof.json"), &proof.stdout).unwrap();
    let ok = run_ok(&["ledger", "check-proof", p("proof.json").to_str().unwrap(), "--public-key", &k1]);
    assert!(String::from_utf8_lossy(&ok.stdout).contains("signature verifies"));

    // A rotation endorsed by a key nobody trusts introduces nothing.
    let genuine = forge::lines(&ledger);
    let (mine, next) = (forge::forger_key(3), forge::forger_key(4));
    let forged = [
        raw("rotation", forge::rotation_body(&mine, &next.verifying_key(), &mine)),
        raw("error", json!({ "error": "forged" })),
        raw("checkpoint", json!({})),
    ];
    let t = p("forged-rotation.jsonl");
    forge::write_lines(&t, &forge::extend(&genuine, &forged, Some(&next)));
    let at = genuine.len();
    verify_fails(&t, &["--public-key", &k1], &format!("record {at}: key rotation endorsed by key"));
    python_agrees(&t, &["--public-key", &k1], false);
    verify_ok(&t, &[]);
    python_agrees(&t, &[], true);
    // Naming a trusted old key does not help without its signature.
    let k3_secret = forge::read_key(&p("k3"));
    let forged =
        [raw("rotation", forge::rotation_body(&k3_secret, &next.verifying_key(), &mine)), raw("checkpoint", json!({}))];
    forge::write_lines(&t, &forge::extend(&genuine, &forged, Some(&next)));
    verify_fails(&t, &["--public-key", &k1], &format!("record {at}: the key rotation's signature does not verify"));
    python_agrees(&t, &["--public-key", &k1], false);
    verify_fails(&t, &[], &format!("record {at}: the key rotation's signature does not verify"));
    python_agrees(&t, &[], false);
}

#[test]
fn crafted_bytes_give_an_error_naming_the_line_never_a_panic() {
    let c = case();
    let genuine = forge::lines(&c.ledger);
    let last = genuine.len() - 1;
    // A two-byte character straddling the boundary between the hash and the signature.
    let l = &genuine[last];
    let at = l.find("\",\"sig\":\"").unwrap();
    let crafted = format!("{}é{}", &l[..at - 1], &l[at + 1..]);
    assert_eq!(crafted.len(), l.len());
    let mut lines = genuine.clone();
    lines[last] = crafted.clone();
    let t = c.path("crafted.jsonl");
    forge::write_lines(&t, &lines);
    verify_fails(&t, &[], &format!("record {last}:"));
    verify_fails(&t, &["--public-key", &c.pubkey], &format!("record {last}:"));
    python_agrees(&t, &[], false);
    let prove = run(&["ledger", "prove", t.to_str().unwrap(), "--record", "1"]);
    assert_eq!(prove.status.code(), Some(1), "{}", String::from_utf8_lossy(&prove.stderr));
    assert!(String::from_utf8_lossy(&prove.stderr).contains(&format!("record {last}:")));

    // The daemon reads the ledger when it starts: an error naming the line, not a panic.
    let cfg = c.path("cameras.toml");
    std::fs::write(
        &cfg,
        format!("[daemon]\nledger = \"{}\"\noutput_dir = \"{}\"\n", t.display(), c.path("out").display()),
    )
    .unwrap();
    let d = run(&["run", "--config", cfg.to_str().unwrap(), "--once"]);
    let err = String::from_utf8_lossy(&d.stderr);
    assert_eq!(d.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked") && err.contains(&format!("record {last}:")), "{err}");

    // Invalid UTF-8, a NUL byte, a line of nothing.
    for junk in [&b"\xff\xfe"[..], b"\0", b"", b"{}", b"{\"seq\":0}"] {
        let mut bytes = std::fs::read(&c.ledger).unwrap();
        bytes.extend_from_slice(junk);
        bytes.push(b'\n');
        std::fs::write(&t, &bytes).unwrap();
        verify_fails(&t, &[], &format!("record {}:", genuine.len()));
        python_agrees(&t, &[], false);
    }
}

#[test]
fn checkpoint_kept_elsewhere_must_be_in_the_ledger_and_trusted() {
    let c = case();
    let genuine = forge::lines(&c.ledger);
    let kept = c.path("kept.jsonl");
    let cp = genuine.last().unwrap().clone();
    std::fs::write(&kept, format!("{cp}\n")).unwrap();
    verify_ok(&c.ledger, &["--checkpoint", kept.to_str().unwrap()]);
    verify_ok(&c.ledger, &["--public-key", &c.pubkey, "--checkpoint", kept.to_str().unwrap()]);
    python_agrees(&c.ledger, &["--public-key", &c.pubkey, "--checkpoint", kept.to_str().unwrap()], true);

    // Truncated back to the first session's checkpoint: a valid shorter ledger, signed and
    // covered, which only the kept checkpoint shows to be short.
    let first_cp = genuine.iter().position(|l| l.contains("\"kind\":\"checkpoint\"")).unwrap();
    let t = c.path("short.jsonl");
    forge::write_lines(&t, &genuine[..=first_cp]);
    verify_ok(&t, &["--public-key", &c.pubkey, "--skip-files"]);
    verify_fails(&t, &["--public-key", &c.pubkey, "--checkpoint", kept.to_str().unwrap()], "truncated");
    verify_fails(&t, &["--checkpoint", kept.to_str().unwrap()], "truncated");
    python_agrees(&t, &["--checkpoint", kept.to_str().unwrap()], false);

    // A kept checkpoint that is not a checkpoint, or not signed by a trusted key.
    std::fs::write(&kept, format!("{}\n", genuine[1])).unwrap();
    verify_fails(&c.ledger, &["--checkpoint", kept.to_str().unwrap()], "not a checkpoint");
    let mine = forge::forger_key(9);
    let mut recs = forge::split(&genuine);
    for r in recs.iter_mut().filter(|r| r.kind == "start") {
        announce(r, Some(&mine));
    }
    let resigned = forge::reseal(&recs, Some(&mine));
    forge::write_lines(&t, &resigned);
    std::fs::write(&kept, format!("{}\n", resigned.last().unwrap())).unwrap();
    verify_ok(&t, &["--checkpoint", kept.to_str().unwrap()]);
    verify_fails(&t, &["--public-key", &c.pubkey, "--checkpoint", kept.to_str().unwrap()], "not trusted");
    python_agrees(&t, &["--public-key", &c.pubkey, "--checkpoint", kept.to_str().unwrap()], false);
}

/// Ledger edits that keep every hash and tree head right but leave the canonical form: both
/// verifiers reject each one and name the record.
#[test]
fn lines_not_in_canonical_form_are_rejected_by_both_verifiers() {
    let c = case();
    let recs = forge::split(&forge::lines(&c.ledger));
    let t = c.path("noncanonical.jsonl");
    // Sanity: resealing without changes (and without signatures) verifies.
    forge::write_lines(&t, &forge::reseal(&recs, None));
    verify_ok(&t, &[]);
    python_agrees(&t, &[], true);
    type Mangle = Box<dyn Fn(String) -> String>;
    let cases: Vec<(&str, Mangle)> = vec![
        ("a space after a colon", Box::new(|s: String| s.replacen("\"body\":{", "\"body\": {", 1))),
        ("a space before the body", Box::new(|s: String| s.replacen(",\"body\"", " ,\"body\"", 1))),
        ("a tab in the body", Box::new(|s: String| s.replacen("\"sha256\":", "\"sha256\":\t", 1))),
        (
            "unsorted keys",
            Box::new(|s: String| {
                s.replacen(",\"command\":\"flatten\",\"path\"", ",\"path\"", 1).replacen(
                    ",\"sha256\"",
                    ",\"command\":\"flatten\",\"sha256\"",
                    1,
                )
            }),
        ),
        (
            "top-level member order",
            Box::new(|s: String| {
                let t = s.find(",\"time\":").unwrap();
                let k = s.find(",\"kind\":").unwrap();
                let p = s.find(",\"prev\":").unwrap();
                format!("{}{}{}{}", &s[..t], &s[k..p], &s[t..k], &s[p..])
            }),
        ),
        ("a duplicate key", Box::new(|s: String| s.replacen(",\"command\":", ",\"command\":\"x\",\"command\":", 1))),
        ("an exponent in capitals", Box::new(|s: String| s.replacen("\"size\":", "\"size\":1E0,\"sizf\":", 1))),
        ("a number with a trailing zero", Box::new(|s: String| s.replacen("\"size\":", "\"size\":1.50,\"sizf\":", 1))),
        ("an integer written as a float", Box::new(|s: String| s.replacen("\"seq\":1,", "\"seq\":1.0,", 1))),
        ("a negative zero integer", Box::new(|s: String| s.replacen("\"size\":", "\"size\":-0,\"sizf\":", 1))),
        ("an escaped slash", Box::new(|s: String| s.replacen("\"abs_path\":\"/", "\"abs_path\":\"\\/", 1))),
        ("a needless unicode escape", Box::new(|s: String| s.replacen("\"command\":\"f", "\"command\":\"\\u0066", 1))),
        (
            "an upper-case unicode escape",
            Box::new(|s: String| s.replacen("\"command\":\"f", "\"command\":\"\\u001Ff", 1)),
        ),
        (
            "a time without milliseconds",
            Box::new(|s: String| {
                let at = s.find("\"time\":\"").unwrap() + 8 + 19;
                format!("{}{}", &s[..at], &s[at + 4..])
            }),
        ),
        ("an unknown kind", Box::new(|s: String| s.replacen("\"kind\":\"input\"", "\"kind\":\"inputs\"", 1))),
        ("an extra member", Box::new(|s: String| s.replacen(",\"body\":", ",\"note\":1,\"body\":", 1))),
        ("a byte-order mark", Box::new(|s: String| format!("\u{feff}{s}"))),
    ];
    for (what, f) in &cases {
        let lines = forge::reseal_with(&recs, None, |seq, s| if seq == 1 { f(s) } else { s });
        assert_ne!(lines[1], forge::reseal(&recs, None)[1], "{what}: no change");
        forge::write_lines(&t, &lines);
        let out = verify(&t, &[]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: accepted");
        assert!(err.contains(&format!("{}: cannot decode: record 1:", t.display())), "{what}: {err}");
        let py = python(&t, &[]);
        assert!(!py.status.success(), "{what}: the independent verifier accepts it");
        assert!(String::from_utf8_lossy(&py.stderr).contains("record 1:"), "{what}");
    }
}

enum Files {
    Untouched,
    AlterOutput,
    DeleteOutput,
    ReplaceInput,
    DeleteInput,
}

/// The table of docs/ledger.md ("What each check catches"): every tamper case against every
/// way of verifying, for both verifiers. `true` = caught.
#[test]
fn the_tamper_matrix_matches_the_documented_table_for_both_verifiers() {
    let c = case();
    let genuine = forge::lines(&c.ledger);
    let recs = forge::split(&genuine);
    let n = genuine.len();
    let kept = c.path("kept.jsonl");
    std::fs::write(&kept, format!("{}\n", genuine[n - 1])).unwrap();
    let kept_s = kept.to_str().unwrap().to_string();
    let modes: [(&str, Vec<String>); 4] = [
        ("no key", vec![]),
        ("trusted key", vec!["--public-key".into(), c.pubkey.clone()]),
        (
            "trusted key + kept checkpoint",
            vec!["--public-key".into(), c.pubkey.clone(), "--checkpoint".into(), kept_s.clone()],
        ),
        ("kept checkpoint, no key", vec!["--checkpoint".into(), kept_s.clone()]),
    ];
    let mine = forge::forger_key(11);
    let next = forge::forger_key(12);
    let edited = |f: &dyn Fn(&mut Vec<Raw>)| {
        let mut r = recs.clone();
        f(&mut r);
        r
    };
    let edit_width = |r: &mut Vec<Raw>| r[2].body = r[2].body.replacen("\"width\":256", "\"width\":257", 1);
    let mut own_start = raw("start", json!({ "pid": 1 }));
    announce(&mut own_start, Some(&mine));
    let lost = c.outputs[0].to_string_lossy().to_string();
    let recovery = raw(
        "recovery",
        json!({ "completed_outputs": [], "lost_outputs": [lost], "truncated_bytes": 0, "unclean_shutdown": true }),
    );
    let first_cp = genuine.iter().position(|l| l.contains("\"kind\":\"checkpoint\"")).unwrap();
    let mut torn = genuine.clone();
    torn.push(genuine[2][..40].to_string());
    let input_rec: serde_json::Value =
        serde_json::from_str(genuine.iter().find(|l| l.contains("\"kind\":\"input\"")).unwrap()).unwrap();
    let excuse = raw(
        "superseded",
        json!({ "path": input_rec["body"]["path"], "previous_sha256": input_rec["body"]["sha256"], "sha256": "0".repeat(64) }),
    );

    let no_resign = |v: Vec<String>| v;
    let cases: Vec<(&str, Vec<String>, Files, [bool; 4])> = vec![
        (
            "edit a value",
            {
                let mut l = genuine.clone();
                l[2] = l[2].replacen("\"width\":256", "\"width\":257", 1);
                l
            },
            Files::Untouched,
            [true; 4],
        ),
        (
            "edit a value, rehash and reseal",
            forge::reseal(&edited(&edit_width), None),
            Files::Untouched,
            [false, true, true, true],
        ),
        (
            "delete a record",
            {
                let mut l = genuine.clone();
                l.remove(3);
                l
            },
            Files::Untouched,
            [true; 4],
        ),
        (
            "delete a record and reseal",
            forge::reseal(
                &edited(&|r| {
                    r.remove(2);
                }),
                None,
            ),
            Files::Untouched,
            [false, true, true, true],
        ),
        (
            "swap two records",
            {
                let mut l = genuine.clone();
                l.swap(1, 2);
                l
            },
            Files::Untouched,
            [true; 4],
        ),
        (
            "swap two records and reseal",
            forge::reseal(&edited(&|r| r.swap(1, 2)), None),
            Files::Untouched,
            [false, true, true, true],
        ),
        (
            "insert a record with rehash",
            forge::reseal(&edited(&|r| r.insert(3, raw("error", json!({ "error": "x" })))), None),
            Files::Untouched,
            [false, true, true, true],
        ),
        (
            "strip the signatures",
            forge::reseal(
                &edited(&|r| {
                    for s in r.iter_mut().filter(|s| s.kind == "start") {
                        announce(s, None)
                    }
                }),
                None,
            ),
            Files::Untouched,
            [false, true, true, true],
        ),
        (
            "re-sign with another key",
            forge::reseal(
                &edited(&|r| {
                    for s in r.iter_mut().filter(|s| s.kind == "start") {
                        announce(s, Some(&mine))
                    }
                }),
                Some(&mine),
            ),
            Files::Untouched,
            [false, true, true, true],
        ),
        (
            "append after the last checkpoint",
            forge::extend(&genuine, &[raw("error", json!({ "error": "x" }))], None),
            Files::Untouched,
            [false, true, true, false],
        ),
        (
            "append and seal with the forger's checkpoint",
            forge::extend(
                &genuine,
                &[own_start.clone(), raw("error", json!({ "error": "x" })), raw("checkpoint", json!({}))],
                Some(&mine),
            ),
            Files::Untouched,
            [false, true, true, false],
        ),
        (
            "forged recovery, output deleted",
            forge::extend(&genuine, std::slice::from_ref(&recovery), None),
            Files::DeleteOutput,
            [true; 4],
        ),
        (
            "fake unfinished session, forged recovery, output deleted",
            forge::extend(&genuine, &[raw("start", json!({ "pid": 1 })), recovery.clone()], None),
            Files::DeleteOutput,
            [false, true, true, false],
        ),
        (
            "forged key rotation to the forger's key",
            forge::extend(
                &genuine,
                &[
                    raw("rotation", forge::rotation_body(&mine, &next.verifying_key(), &mine)),
                    raw("checkpoint", json!({})),
                ],
                Some(&next),
            ),
            Files::Untouched,
            [false, true, true, false],
        ),
        (
            "rotation from the trusted key without its signature",
            forge::extend(
                &genuine,
                &[
                    raw("rotation", forge::rotation_body(&forge::read_key(&c.key), &next.verifying_key(), &mine)),
                    raw("checkpoint", json!({})),
                ],
                Some(&next),
            ),
            Files::Untouched,
            [true; 4],
        ),
        (
            "truncate at a signed checkpoint",
            no_resign(genuine[..=first_cp].to_vec()),
            Files::Untouched,
            [false, false, true, true],
        ),
        ("truncate inside a session", genuine[..n - 2].to_vec(), Files::Untouched, [false, true, true, true]),
        ("a torn last line", torn, Files::Untouched, [true; 4]),
        (
            "a line not in canonical form, resealed",
            forge::reseal_with(&recs, None, |s, t| if s == 1 { t.replacen("\"body\":{", "\"body\": {", 1) } else { t }),
            Files::Untouched,
            [true; 4],
        ),
        ("an altered output file", genuine.clone(), Files::AlterOutput, [true; 4]),
        ("a deleted output file", genuine.clone(), Files::DeleteOutput, [true; 4]),
        ("a replaced input file", genuine.clone(), Files::ReplaceInput, [true; 4]),
        (
            "a replaced input file, with a forged superseded record",
            forge::extend(&genuine, std::slice::from_ref(&excuse), None),
            Files::ReplaceInput,
            [false, true, true, false],
        ),
        ("a deleted input file", genuine.clone(), Files::DeleteInput, [true; 4]),
    ];
    let t = c.path("tampered.jsonl");
    let (output, input) = (std::fs::read(&c.outputs[0]).unwrap(), std::fs::read(&c.input).unwrap());
    let mut wrong = Vec::new();
    let mut table = String::new();
    for (name, lines, files, expect) in &cases {
        if name == &"a torn last line" {
            let mut text = lines[..lines.len() - 1].iter().map(|s| format!("{s}\n")).collect::<String>();
            text.push_str(lines.last().unwrap());
            std::fs::write(&t, text).unwrap();
        } else {
            forge::write_lines(&t, lines);
        }
        match files {
            Files::Untouched => {}
            Files::AlterOutput => {
                let mut b = output.clone();
                let m = b.len() / 2;
                b[m] ^= 1;
                std::fs::write(&c.outputs[0], b).unwrap();
            }
            Files::DeleteOutput => std::fs::remove_file(&c.outputs[0]).unwrap(),
            Files::ReplaceInput => std::fs::write(&c.input, b"not the recorded input").unwrap(),
            Files::DeleteInput => std::fs::remove_file(&c.input).unwrap(),
        }
        let mut row = format!("| {name} |");
        for ((mode, args), want) in modes.iter().zip(expect) {
            let a: Vec<&str> = args.iter().map(String::as_str).collect();
            let rust = !verify(&t, &a).status.success();
            let py = !python(&t, &a).status.success();
            row.push_str(if rust { " caught |" } else { " not caught |" });
            if rust != *want || py != *want {
                wrong.push(format!(
                    "{name} / {mode}: expected caught={want}, verify caught={rust}, verify_ledger.py caught={py}"
                ));
            }
        }
        table.push_str(&row);
        table.push('\n');
        std::fs::write(&c.outputs[0], &output).unwrap();
        std::fs::write(&c.input, &input).unwrap();
    }
    eprintln!("{table}");
    assert!(wrong.is_empty(), "{wrong:#?}");
}
