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
    verify_fails(&c.ledger, &["--public-key", &format!("{}.pub", other.display())], "which is not trusted");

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
    // Paths inside the ledger's folder are recorded relative to it.
    let recorded: std::collections::BTreeSet<String> = records
        .iter()
        .filter(|r| r.kind == "output")
        .map(|r| dir.path().join(r.body["path"].as_str().unwrap()).to_string_lossy().into_owned())
        .collect();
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
    // Every session that got as far as its start record was killed, except the last: each is
    // followed by exactly one recovery (a kill before a writer opened the ledger, as happens
    // under load, leaves nothing to recover).
    let starts = text.matches("\"kind\":\"start\"").count();
    assert_eq!(recoveries, starts - 1, "each killed session should be followed by a recovery");
    assert!(recoveries >= 3, "the kills barely hit a running writer ({recoveries} recoveries)");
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

fn prove_and_check(ledger: &Path, n: usize, pubkey: &str, dir: &Path) -> Result<String, String> {
    let out = run(&["ledger", "prove", ledger.to_str().unwrap(), "--record", &n.to_string()]);
    if !out.status.success() {
        return Err(format!("prove: {}", String::from_utf8_lossy(&out.stderr)));
    }
    let proof = dir.join(format!("proof-{n}.json"));
    std::fs::write(&proof, &out.stdout).unwrap();
    let ok = run(&["ledger", "check-proof", proof.to_str().unwrap(), "--public-key", pubkey]);
    if !ok.status.success() {
        return Err(format!("check-proof: {}", String::from_utf8_lossy(&ok.stderr)));
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py");
    let py = Command::new("/usr/bin/python3")
        .args([script, "--check-proof", proof.to_str().unwrap(), "--public-key", pubkey])
        .output()
        .expect("python3");
    if !py.status.success() {
        return Err(format!("verify_ledger.py --check-proof: {}", String::from_utf8_lossy(&py.stderr)));
    }
    let p: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    Ok(p["record"].as_str().unwrap_or("").to_string())
}

/// serde_json's default float parsing is not exact: a proof rebuilt from parsed values gets
/// some floats one digit wrong. Proofs are made from the stored bytes, so every record of a
/// ledger full of floats proves, and the proof carries the stored line byte for byte.
#[test]
fn every_record_of_a_ledger_with_many_float_parameters_is_proven() {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", p("key").to_str().unwrap()]);
    run_ok(&["synth", "-o", p("eq.png").to_str().unwrap(), "--size", "512x256", "--supersample", "1"]);
    let ledger = p("ledger.jsonl");
    for (i, az) in
        ["84", "-46", "-64", "12.5", "33.3333", "-71.2", "123.456789", "151", "-170", "99"].iter().enumerate()
    {
        run_ok(&[
            "flatten",
            p("eq.png").to_str().unwrap(),
            "-o",
            p(&format!("v{i}.png")).to_str().unwrap(),
            &format!("--azimuth={az}"),
            "--elevation=-47",
            "--hfov",
            "60",
            "--size",
            "160x120",
            "--ledger",
            ledger.to_str().unwrap(),
            "--signing-key",
            p("key").to_str().unwrap(),
        ]);
    }
    let stored = lines(&ledger);
    assert_eq!(stored.len(), 60);
    let pubkey = format!("{}.pub", p("key").display());
    let mut unproven = Vec::new();
    // Every record but the last checkpoint (which no later checkpoint covers).
    for (n, line) in stored.iter().enumerate().take(stored.len() - 1) {
        match prove_and_check(&ledger, n, &pubkey, dir.path()) {
            Ok(rec) => assert_eq!(&rec, line, "record {n}: the proof does not carry the stored line"),
            Err(e) => unproven.push(format!("{n}: {e}")),
        }
    }
    assert!(unproven.is_empty(), "{} of {} records cannot be proven: {unproven:#?}", unproven.len(), stored.len() - 1);
    run_ok(&["verify", ledger.to_str().unwrap(), "--public-key", &pubkey, "--reproduce"]);
    let py = python_verifier(&ledger, Some(Path::new(&pubkey)));
    assert!(py.status.success(), "independent verifier: {}", String::from_utf8_lossy(&py.stderr));
}

fn clip(dir: &Path) -> PathBuf {
    let eq = dir.join("clip.png");
    run_ok(&["synth", "-o", eq.to_str().unwrap(), "--size", "320x160", "--supersample", "1"]);
    let out = dir.join("clip.mp4");
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-loop", "1", "-framerate", "30", "-i", eq.to_str().unwrap()])
        .args(["-vf", "scroll=horizontal=0.01,format=yuv420p", "-frames:v", "12", "-c:v", "libx264", "-g", "6"])
        .arg(&out)
        .status()
        .expect("ffmpeg");
    assert!(st.success());
    out
}

/// The writer's own records (start, input, frame, output, extract, measure, recovery,
/// rotation, checkpoint, stop) from the real commands, and every other kind through the
/// library with awkward values: both verifiers agree, and every covered record proves.
#[test]
fn the_independent_verifier_agrees_on_ledgers_with_every_record_kind() {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", p("k1").to_str().unwrap()]);
    run_ok(&["keygen", "--rotate", p("k1").to_str().unwrap(), p("k2").to_str().unwrap()]);
    let ledger = p("ledger.jsonl");
    let video = clip(dir.path());
    let cfg = p("cameras.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nledger = \"{}\"\nsigning_key = \"{}\"\n[[camera]]\nname = \"room\"\n[[camera.view]]\nname = \"front\"\nazimuth = 33.3333\nelevation = -12.5\nsize = [96, 64]\n",
            ledger.display(),
            p("k1").display()
        ),
    )
    .unwrap();
    let case = p("case");
    run_ok(&[
        "extract",
        video.to_str().unwrap(),
        "--at",
        "frame:5",
        "--config",
        cfg.to_str().unwrap(),
        "--camera",
        "room",
        "--out",
        case.to_str().unwrap(),
    ]);
    let eq = p("clip.png");
    run_ok(&[
        "measure",
        eq.to_str().unwrap(),
        "--feet",
        "170.5,120.5",
        "--head",
        "170.5,60.5",
        "--camera-height",
        "150",
        "--ledger",
        ledger.to_str().unwrap(),
        "--signing-key",
        p("k1").to_str().unwrap(),
    ]);
    // A torn last line, recovered by the next writer, which holds the rotated key.
    let mut bytes = std::fs::read(&ledger).unwrap();
    bytes.extend_from_slice(b"{\"seq\":");
    std::fs::write(&ledger, &bytes).unwrap();
    run_ok(&[
        "flatten",
        eq.to_str().unwrap(),
        "-o",
        p("f.jpg").to_str().unwrap(),
        "--azimuth=-71.2",
        "--size",
        "64x48",
        "--ledger",
        ledger.to_str().unwrap(),
        "--signing-key",
        p("k2").to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&ledger).unwrap();
    for k in ["start", "input", "frame", "output", "extract", "measure", "recovery", "rotation", "checkpoint", "stop"] {
        assert!(text.contains(&format!("\"kind\":\"{k}\"")), "no {k} record");
    }
    let k1 = format!("{}.pub", p("k1").display());
    run_ok(&["verify", ledger.to_str().unwrap(), "--public-key", &k1, "--reproduce"]);
    let py = python_verifier(&ledger, Some(Path::new(&k1)));
    assert!(py.status.success(), "independent verifier: {}", String::from_utf8_lossy(&py.stderr));
    let stored = lines(&ledger);
    for n in 0..stored.len() - 1 {
        prove_and_check(&ledger, n, &k1, dir.path()).unwrap_or_else(|e| panic!("record {n}: {e}"));
    }

    // Every other kind, with values at the edges of the number and string formats.
    let other = p("other.jsonl");
    let key = flat360::provenance::keys::read_signing(&p("k2")).unwrap();
    let (mut l, _) = flat360::provenance::Ledger::open(&other, Some(key)).unwrap();
    l.set_checkpoint_every(4);
    let awkward = serde_json::json!({
        "floats": [0.1, -0.0, 1e-7, 1e-5, 1.5e16, 1e15, 5e-324, 1.7976931348623157e308, -46.0, 123.456789, 33.3333],
        "ints": [0, -1, u64::MAX, i64::MIN],
        "strings": ["é", "\u{2028}", "\u{7f}", "\u{1}\u{1f}\t\n\r\u{8}\u{c}", "\"\\/", "😀", ""],
        "nested": { "b": { "z": 1, "a": [ { "y": null, "x": true } ] }, "a": false },
    });
    for k in [
        "error",
        "retired",
        "duplicate",
        "processed",
        "failed",
        "interrupted",
        "connect",
        "gap",
        "disconnect",
        "reload",
        "config",
        "summary",
        "frame",
        "input",
        "extract",
        "measure",
    ] {
        let mut b = awkward.clone();
        b["kind_is"] = serde_json::json!(k);
        if k == "input" {
            b["path"] = serde_json::json!(eq.to_string_lossy());
            b["sha256"] = serde_json::json!(flat360::provenance::record::sha256_file(&eq).unwrap().0);
            b["size"] = serde_json::json!(std::fs::metadata(&eq).unwrap().len());
        }
        if k == "retired" {
            b["paths"] = serde_json::json!([]);
        }
        l.append_json(k.parse().unwrap(), b).unwrap();
    }
    l.close().unwrap();
    let k2 = format!("{}.pub", p("k2").display());
    run_ok(&["verify", other.to_str().unwrap(), "--public-key", &k2]);
    let py = python_verifier(&other, Some(Path::new(&k2)));
    assert!(py.status.success(), "independent verifier: {}", String::from_utf8_lossy(&py.stderr));
    let stored = lines(&other);
    for n in 0..stored.len() - 1 {
        prove_and_check(&other, n, &k2, dir.path()).unwrap_or_else(|e| panic!("record {n}: {e}"));
    }
}

/// The daemon reads the ledger before its writer opens it: a torn last line (a crash
/// mid-write) is left for the writer to cut off and record, not a reason to refuse to start.
#[test]
fn the_daemon_starts_on_a_ledger_whose_last_line_is_torn() {
    let c = case();
    let mut bytes = std::fs::read(&c.ledger).unwrap();
    bytes.extend_from_slice(b"{\"seq\":12,\"ti");
    std::fs::write(&c.ledger, &bytes).unwrap();
    let cfg = c.dir.path().join("cameras.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nledger = \"{}\"\noutput_dir = \"{}\"\nsigning_key = \"{}\"\n",
            c.ledger.display(),
            c.dir.path().join("out").display(),
            c.key.display()
        ),
    )
    .unwrap();
    let out = run(&["run", "--config", cfg.to_str().unwrap(), "--once"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let all = lines(&c.ledger).join("\n");
    assert!(all.contains("\"kind\":\"recovery\"") && all.contains("\"truncated_bytes\":13"), "recovery not recorded");
    let pubkey = format!("{}.pub", c.key.display());
    run_ok(&["verify", c.ledger.to_str().unwrap(), "--public-key", &pubkey]);
    let py = python_verifier(&c.ledger, Some(Path::new(&pubkey)));
    assert!(py.status.success(), "independent verifier: {}", String::from_utf8_lossy(&py.stderr));
}
