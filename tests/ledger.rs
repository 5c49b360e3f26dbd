//! The provenance ledger: tampering of every kind is detected and named, a torn line and
//! `kill -9` are recovered from, proofs verify, and an independent verifier (Python) agrees.

mod common;

use common::{run, run_ok, tempdir};
use std::path::{Path, PathBuf};
use std::process::Command;

struct Case {
    dir: tempfile::TempDir,
    ledger: PathBuf,
    key: PathBuf,
    input: PathBuf,
    outputs: Vec<PathBuf>,
}

/// Two signed flatten runs into one ledger.
fn case() -> Case {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", p("key").to_str().unwrap()]);
    run_ok(&["synth", "-o", p("eq.png").to_str().unwrap(), "--size", "512x256", "--supersample", "1"]);
    let mut outputs = Vec::new();
    for (name, az) in [("a.png", "0"), ("b.jpg", "120")] {
        run_ok(&[
            "flatten",
            p("eq.png").to_str().unwrap(),
            "-o",
            p(name).to_str().unwrap(),
            "--azimuth",
            az,
            "--size",
            "160x120",
            "--ledger",
            p("ledger.jsonl").to_str().unwrap(),
            "--signing-key",
            p("key").to_str().unwrap(),
        ]);
        outputs.push(p(name));
    }
    Case { ledger: p("ledger.jsonl"), key: p("key"), input: p("eq.png"), outputs, dir }
}

fn verify_fails(ledger: &Path, extra: &[&str], expect: &str) {
    let mut a = vec!["verify", ledger.to_str().unwrap()];
    a.extend_from_slice(extra);
    let out = run(&a);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "verify should fail ({expect}); stdout {}", String::from_utf8_lossy(&out.stdout));
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(expect), "{err:?} does not mention {expect:?}");
}

fn lines(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p).unwrap().lines().map(String::from).collect()
}

fn write_lines(p: &Path, l: &[String]) {
    std::fs::write(p, l.iter().map(|s| format!("{s}\n")).collect::<String>()).unwrap();
}

fn python_verifier(ledger: &Path, key: Option<&Path>) -> std::process::Output {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py");
    let mut c = Command::new("/usr/bin/python3");
    c.arg(script).arg(ledger);
    if let Some(k) = key {
        c.arg("--public-key").arg(k);
    }
    c.output().expect("python3 (make test installs it)")
}

#[test]
fn the_untouched_ledger_verifies_and_every_output_is_reproduced() {
    let c = case();
    let pubkey = format!("{}.pub", c.key.display());
    let out = run_ok(&["verify", c.ledger.to_str().unwrap(), "--public-key", &pubkey, "--reproduce"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("2 outputs re-created bit for bit"), "{text}");
    assert!(text.contains("4 files re-hashed"), "{text}");
    let py = python_verifier(&c.ledger, Some(Path::new(&pubkey)));
    assert!(py.status.success(), "independent verifier: {}", String::from_utf8_lossy(&py.stderr));
    // Every kind the issue lists is there, with the program's identity.
    let all = lines(&c.ledger).join("\n");
    for k in [
        "\"kind\":\"start\"",
        "\"kind\":\"input\"",
        "\"kind\":\"frame\"",
        "\"kind\":\"output\"",
        "\"kind\":\"checkpoint\"",
        "\"kind\":\"stop\"",
        "\"lut_sha256\"",
        "\"version\":\"0.1.0\"",
    ] {
        assert!(all.contains(k), "missing {k}");
    }
}

#[test]
fn every_kind_of_tampering_is_detected_and_named() {
    let c = case();
    let original = lines(&c.ledger);
    let pubkey = format!("{}.pub", c.key.display());
    let t = c.dir.path().join("t.jsonl");

    // An edited value.
    let mut l = original.clone();
    l[2] = l[2].replacen("\"width\":512", "\"width\":513", 1);
    assert_ne!(l[2], original[2]);
    write_lines(&t, &l);
    verify_fails(&t, &[], "record 2: hash does not match");
    assert!(!python_verifier(&t, None).status.success());

    // A deleted record.
    let mut l = original.clone();
    l.remove(3);
    write_lines(&t, &l);
    verify_fails(&t, &[], "record 3: sequence number 4");

    // Two records swapped.
    let mut l = original.clone();
    l.swap(4, 5);
    write_lines(&t, &l);
    verify_fails(&t, &[], "record 4: sequence number 5");

    // A record inserted (a copy of another, with its sequence number rewritten and rehashed
    // would break the chain; a plain copy breaks the numbering).
    let mut l = original.clone();
    l.insert(3, original[2].clone());
    write_lines(&t, &l);
    verify_fails(&t, &[], "record 3: sequence number 2");

    // A forged record that is internally consistent but does not chain.
    let mut l = original.clone();
    let forged =
        original[3].replace(&original[3][original[3].find("\"prev\":\"").unwrap() + 8..][..64], &"1".repeat(64));
    l[3] = forged;
    write_lines(&t, &l);
    verify_fails(&t, &[], "record 3:");

    // The tail truncated at a record boundary: caught against a retained checkpoint.
    let cp_line = original.iter().rev().find(|s| s.contains("\"kind\":\"checkpoint\"")).unwrap();
    let cp = c.dir.path().join("retained-checkpoint.json");
    std::fs::write(&cp, cp_line).unwrap();
    write_lines(&t, &original[..original.len() - 3]);
    verify_fails(&t, &["--checkpoint", cp.to_str().unwrap()], "truncated");
    run_ok(&["verify", c.ledger.to_str().unwrap(), "--checkpoint", cp.to_str().unwrap()]);

    // A wrong signature, and the right signature checked against another key.
    let mut l = original.clone();
    let last = l.len() - 1;
    let sig_at = l[last].find("\"sig\":\"").unwrap() + 7;
    let flipped = if &l[last][sig_at..sig_at + 1] == "0" { "1" } else { "0" };
    l[last].replace_range(sig_at..sig_at + 1, flipped);
    write_lines(&t, &l);
    verify_fails(&t, &["--public-key", &pubkey], &format!("record {last}: wrong signature"));
    let other = c.dir.path().join("other");
    run_ok(&["keygen", other.to_str().unwrap()]);
    verify_fails(&c.ledger, &["--public-key", &format!("{}.pub", other.display())], "signed by another key");

    // An altered output file.
    let saved = std::fs::read(&c.outputs[0]).unwrap();
    let mut changed = saved.clone();
    let n = changed.len();
    changed[n / 2] ^= 1;
    std::fs::write(&c.outputs[0], &changed).unwrap();
    verify_fails(&c.ledger, &[], &format!("output {}: SHA-256 does not match", c.outputs[0].display()));
    std::fs::write(&c.outputs[0], &saved).unwrap();

    // A replaced input file.
    let input = std::fs::read(&c.input).unwrap();
    run_ok(&[
        "synth",
        "-o",
        c.input.to_str().unwrap(),
        "--size",
        "512x256",
        "--supersample",
        "1",
        "--camera-height",
        "140",
    ]);
    verify_fails(&c.ledger, &[], &format!("input {}: SHA-256 does not match (replaced or altered)", c.input.display()));
    std::fs::write(&c.input, &input).unwrap();

    // A torn last line.
    let mut bytes = std::fs::read(&c.ledger).unwrap();
    bytes.extend_from_slice(&original[2].as_bytes()[..40]);
    std::fs::write(&t, &bytes).unwrap();
    verify_fails(&t, &[], "torn last line");

    // Restored, all is well again.
    run_ok(&["verify", c.ledger.to_str().unwrap(), "--public-key", &pubkey, "--reproduce"]);
}

#[test]
fn a_torn_last_line_is_cut_off_and_recorded_by_the_next_writer() {
    let c = case();
    let mut bytes = std::fs::read(&c.ledger).unwrap();
    let torn = b"{\"seq\":99,\"time\":\"2026";
    bytes.extend_from_slice(torn);
    std::fs::write(&c.ledger, &bytes).unwrap();
    let out = c.dir.path().join("c.png");
    run_ok(&[
        "flatten",
        c.input.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--size",
        "64x48",
        "--ledger",
        c.ledger.to_str().unwrap(),
    ]);
    let all = lines(&c.ledger).join("\n");
    let expect = format!("\"truncated_bytes\":{}", torn.len());
    assert!(all.contains("\"kind\":\"recovery\"") && all.contains(&expect), "recovery not recorded");
    run_ok(&["verify", c.ledger.to_str().unwrap()]);
}

#[test]
fn inclusion_proofs_verify_and_a_forged_one_does_not() {
    let c = case();
    let pubkey = format!("{}.pub", c.key.display());
    let out = run_ok(&["ledger", "prove", c.ledger.to_str().unwrap(), "--record", "3"]);
    let proof = c.dir.path().join("proof.json");
    std::fs::write(&proof, &out.stdout).unwrap();
    let ok = run_ok(&["ledger", "check-proof", proof.to_str().unwrap(), "--public-key", &pubkey]);
    assert!(String::from_utf8_lossy(&ok.stdout).contains("signature verifies"));
    let mut p: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rec = p["record"].as_str().unwrap().replacen("Z\",\"kind\"", "Z \",\"kind\"", 1);
    assert_ne!(rec, p["record"].as_str().unwrap());
    p["record"] = serde_json::Value::String(rec);
    std::fs::write(&proof, p.to_string()).unwrap();
    let bad = run(&["ledger", "check-proof", proof.to_str().unwrap(), "--public-key", &pubkey]);
    assert!(!bad.status.success());
}

#[test]
fn kill_dash_nine_during_heavy_writing_loses_nothing_acknowledged() {
    let dir = tempdir();
    let ledger = dir.path().join("ledger.jsonl");
    let out = dir.path().join("out");
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    for _ in 0..12 {
        let mut child = common::bin()
            .args([
                "ledger",
                "stress",
                ledger.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--count",
                "1000000",
                "--records-per-output",
                "3",
            ])
            .spawn()
            .unwrap();
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        std::thread::sleep(std::time::Duration::from_millis(60 + seed % 300));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
    }
    // A last writer recovers and ends cleanly.
    run_ok(&["ledger", "stress", ledger.to_str().unwrap(), "--out", out.to_str().unwrap(), "--count", "5"]);
    run_ok(&["verify", ledger.to_str().unwrap()]);
    // Outputs and records correspond one to one.
    let text = std::fs::read_to_string(&ledger).unwrap();
    let records: Vec<flat360::provenance::record::Record> =
        text.lines().map(|l| flat360::provenance::record::parse(l).unwrap()).collect();
    let recorded: std::collections::BTreeSet<String> =
        records.iter().filter(|r| r.kind == "output").map(|r| r.body["path"].as_str().unwrap().to_string()).collect();
    let lost: usize =
        records.iter().filter(|r| r.kind == "recovery").map(|r| r.body["lost_outputs"].as_array().unwrap().len()).sum();
    let completed: usize = records
        .iter()
        .filter(|r| r.kind == "recovery")
        .map(|r| r.body["completed_outputs"].as_array().unwrap().len())
        .sum();
    let on_disk: std::collections::BTreeSet<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| !p.file_name().unwrap().to_string_lossy().starts_with('.'))
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    assert_eq!(lost, 0, "outputs were lost");
    assert!(recorded.len() > 50, "the writer barely ran: {}", recorded.len());
    assert_eq!(recorded, on_disk, "outputs and output records differ");
    let recoveries = text.matches("\"kind\":\"recovery\"").count();
    eprintln!(
        "kill -9: {} outputs, {} records, {recoveries} recoveries, {completed} renames completed by recovery",
        recorded.len(),
        records.len()
    );
    assert!(recoveries >= 10, "each kill should be followed by a recovery ({recoveries})");
}

#[test]
fn the_independent_verifier_agrees_on_a_ledger_of_ten_thousand_records() {
    let dir = tempdir();
    let ledger = dir.path().join("ledger.jsonl");
    let key = dir.path().join("key");
    run_ok(&["keygen", key.to_str().unwrap()]);
    run_ok(&[
        "ledger",
        "stress",
        ledger.to_str().unwrap(),
        "--out",
        dir.path().join("out").to_str().unwrap(),
        "--count",
        "2500",
        "--records-per-output",
        "3",
        "--signing-key",
        key.to_str().unwrap(),
    ]);
    let n = lines(&ledger).len();
    assert!(n >= 10_000, "{n} records");
    let pubkey = dir.path().join("key.pub");
    run_ok(&["verify", ledger.to_str().unwrap(), "--public-key", pubkey.to_str().unwrap()]);
    let py = python_verifier(&ledger, Some(&pubkey));
    let text = String::from_utf8_lossy(&py.stdout);
    eprintln!("independent verifier: {text}");
    assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
    assert!(text.contains(&format!("ok: {n} records")));
}
