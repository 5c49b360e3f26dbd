//! The bytes of every record body stay exactly as the ledger format has them (#26): a case
//! that makes every kind of record through the real commands (flatten, extract, measure, a
//! failing flatten, the daemon over a watch folder with a duplicate, a damaged file, a
//! replaced file and retention, the workstation's export, a crash's recovery and a key
//! rotation) is compared, record by record, with `tests/fixtures/ledger_bodies.jsonl`, which
//! the same scenario wrote on the `main` of before the bodies were typed (d05cc6e + this test).
//!
//! What varies between runs is masked before comparing: the record's `time` (and so `prev`,
//! `hash` and `sig`), its `seq` (the views of a recording are recorded by threads of their own,
//! in any order, so each ledger's records are compared as a sorted list), the case folder's absolute path, process ids (`pid`, `.tmp.PID`) and the
//! build's commit. Everything else — member names, nesting, number formats, nulls, order of
//! lists — must be byte for byte the same. The kinds a timed or live source writes (`connect`,
//! `gap`, `disconnect`, `reload`, `interrupted`) are compared the same way in
//! `provenance::body`'s unit tests, against the literals the writers used before.
//!
//! `FLAT360_BLESS=1 cargo test --test ledger_bytes` rewrites the fixture (only when a format
//! change is intended: say so in docs/ledger.md and the commit).

mod common;

use common::serve_kit::{fixture, Server};
use common::{run, run_ok};
use serde_json::{json, Value};
use std::path::Path;

/// A fixed Ed25519 seed, so that keys, fingerprints and signatures are the same every run.
fn write_key(path: &Path, seed: u8) {
    let secret = hex::encode([seed; 32]);
    std::fs::write(path, &secret).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
    let key = flat360::provenance::keys::read_signing(path).unwrap();
    std::fs::write(format!("{}.pub", path.display()), hex::encode(key.verifying_key().to_bytes())).unwrap();
}

/// The record as the comparison sees it: `seq`, `time`, `prev`, `hash` and `sig` (and a checkpoint's
/// `root`, a hash over them) masked, the case
/// folder's path as `<DIR>`, process ids and the build's commit masked.
fn masked(line: &str, dir: &str) -> String {
    let mut v: Value = serde_json::from_str(line).unwrap();
    for k in ["seq", "time", "prev", "hash"] {
        v[k] = json!("…");
    }
    if v.get("sig").is_some() {
        v["sig"] = json!("…");
    }
    let v_kind = v["kind"].as_str().unwrap_or_default().to_string();
    if let Some(b) = v.get_mut("body").and_then(Value::as_object_mut) {
        if b.contains_key("pid") {
            b.insert("pid".into(), json!(0));
        }
        if v_kind == "checkpoint" {
            b.insert("root".into(), json!("…"));
        }
        if v_kind == "config" {
            // The configuration names the case folder.
            b.insert("sha256".into(), json!("…"));
        }
        if let Some(p) = b.get_mut("program").and_then(Value::as_object_mut) {
            p.insert("build".into(), json!("…"));
        }
    }
    let text = serde_json::to_string(&v).unwrap().replace(dir, "<DIR>");
    mask_tmp_pids(&text)
}

/// `.tmp.12345` → `.tmp.PID`.
fn mask_tmp_pids(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(at) = rest.find(".tmp.") {
        out.push_str(&rest[..at + 5]);
        rest = &rest[at + 5..];
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        if digits > 0 {
            out.push_str("PID");
            rest = &rest[digits..];
        }
    }
    out.push_str(rest);
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every route that writes records, into two ledgers (the examiner's and the daemon's) and the
/// workstation's case ledger; returns their lines, masked, in that order.
fn every_kind_of_record() -> Vec<String> {
    let f = fixture();
    let d = f.dir.path();
    let p = |n: &str| d.join(n);
    let (k1, k2) = (p("k1"), p("k2"));
    write_key(&k1, 7);
    write_key(&k2, 9);
    let ledger = p("examiner/ledger.jsonl");
    std::fs::create_dir_all(p("examiner")).unwrap();

    // flatten a still: start, input, frame, output, stop, checkpoint.
    run_ok(&["synth", "-o", s(&p("examiner/eq.png")), "--size", "256x128", "--supersample", "1"]);
    run_ok(&[
        "flatten",
        s(&p("examiner/eq.png")),
        "-o",
        s(&p("examiner/a.png")),
        "--azimuth",
        "30",
        "--size",
        "64x48",
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&k1),
    ]);
    // A flatten that fails: error.
    std::fs::write(p("examiner/broken.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let out = run(&[
        "flatten",
        s(&p("examiner/broken.png")),
        "-o",
        s(&p("examiner/b.png")),
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&k1),
    ]);
    assert!(!out.status.success());
    // A recording through the daemon's pipeline: input, outputs (a video, frames sidecar),
    // summary; and one that fails: error.
    std::fs::write(p("examiner/damaged.mp4"), b"\0\0\0\x20ftypisom not a recording").unwrap();
    for (clip, ok) in [(f.clip.clone(), true), (p("examiner/damaged.mp4"), false)] {
        let out = run(&[
            "flatten",
            s(&clip),
            "--config",
            s(&f.config),
            "--camera",
            "room",
            "--out",
            s(&p("examiner/video")),
            "--ledger",
            s(&ledger),
            "--signing-key",
            s(&k1),
        ]);
        assert_eq!(out.status.success(), ok, "{}", String::from_utf8_lossy(&out.stderr));
    }
    // extract: input, frame, extract, outputs (the untouched frame and two views).
    run_ok(&[
        "extract",
        s(&f.clip),
        "--at",
        "frame:4",
        "--config",
        s(&f.config),
        "--camera",
        "room",
        "--out",
        s(&p("examiner/extract")),
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&k1),
    ]);
    // measure with an annotation: input, output, measure.
    run_ok(&[
        "measure",
        s(&p("examiner/extract/frame_000004_original.png")),
        "--config",
        s(&f.config),
        "--camera",
        "room",
        "--feet",
        "512.5,300.25",
        "--head",
        "512.0,200.0",
        "--camera-height",
        "150",
        "--camera-height-sigma",
        "2.5",
        "--annotate",
        s(&p("examiner/m.png")),
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&k1),
    ]);
    // A crash's torn last line, then a rotated key: recovery, rotation.
    let mut bytes = std::fs::read(&ledger).unwrap();
    bytes.extend_from_slice(b"{\"seq\":99,\"ti");
    std::fs::write(&ledger, &bytes).unwrap();
    let cert = flat360::provenance::keys::Rotation::sign(
        &flat360::provenance::keys::read_signing(&k1).unwrap(),
        &flat360::provenance::keys::read_signing(&k2).unwrap().verifying_key(),
    );
    std::fs::write(format!("{}.rotation", k2.display()), format!("{}\n", cert.line())).unwrap();
    run_ok(&[
        "flatten",
        s(&p("examiner/eq.png")),
        "-o",
        s(&p("examiner/c.jpg")),
        "--view",
        "cylindrical",
        "--size",
        "96x48",
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&k2),
    ]);

    // The daemon: config, inputs, outputs (stills, a video, frames sidecars), processed,
    // duplicate, failed; then a replaced file (superseded) and retention (retired).
    let daemon_cfg = p("daemon.toml");
    let cfg = std::fs::read_to_string(&f.config).unwrap().replacen(
        "[daemon]\n",
        &format!("[daemon]\nsigning_key = \"{}\"\nsettle_seconds = 0.1\n", k1.display()),
        1,
    );
    let cfg = cfg.replace(
        "size = [320, 240]\ninterp = \"bilinear\"\n",
        "size = [320, 240]\ninterp = \"bilinear\"\noutput = \"mp4\"\n",
    );
    let cfg = cfg.replacen("size = [640, 360]\n", "size = [640, 360]\nevery = 10\n", 1);
    std::fs::write(&daemon_cfg, &cfg).unwrap();
    std::fs::copy(&f.clip, f.watch.join("copy.mp4")).unwrap();
    std::fs::write(f.watch.join("damaged.mp4"), b"\0\0\0\x20ftypisom not a recording").unwrap();
    let out = run(&["run", "--config", s(&daemon_cfg), "--once"]);
    assert!(p("daemon/out").is_dir(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::write(f.watch.join("damaged.mp4"), b"\0\0\0\x20ftypisom still not a recording").unwrap();
    let out_dir = p("daemon/out");
    age_outputs(&out_dir);
    let cfg = cfg.replacen("[daemon]\n", "[daemon]\nretention_days = 1.0\n", 1);
    std::fs::write(&daemon_cfg, &cfg).unwrap();
    let out = run(&["run", "--config", s(&daemon_cfg), "--once"]);
    assert!(out.status.code().is_some(), "{}", String::from_utf8_lossy(&out.stderr));

    // The workstation's export into a case: input, frame, outputs, measure.
    let case = p("case");
    {
        let srv = Server::start(&f.config, &case, Some(&k1));
        let recs = srv.json("/api/recordings?camera=room");
        let id = recs
            .as_array()
            .and_then(|a| a.iter().find(|r| r["name"] == "clip.mp4"))
            .and_then(|r| r["id"].as_str())
            .unwrap_or_else(|| panic!("clip.mp4 listed: {recs}"))
            .to_string();
        let export = json!({ "camera": "room", "recording": id, "at": "frame:4", "note": "pole by the door",
            "views": [ { "name": "probe", "azimuth": 30, "elevation": -10, "hfov": 80, "size": [640, 360] } ],
            "measurement": { "feet": [300.0, 280.0], "head": [301.0, 200.0], "camera_height": 150.0 } });
        let (st, r) = srv.post("/api/export", &export);
        assert_eq!(st, 200, "{r}");
    }

    let dir = d.to_str().unwrap().to_string();
    let mut all = Vec::new();
    for l in [ledger, p("daemon/ledger.jsonl"), case.join("ledger.jsonl")] {
        all.push(format!("# {}", l.strip_prefix(d).unwrap().display()));
        // The views of a recording are written by threads of their own, in any order: the
        // records of a ledger are compared as a sorted list.
        let mut records: Vec<String> =
            std::fs::read_to_string(&l).unwrap().lines().map(|line| masked(line, &dir)).collect();
        records.sort();
        all.extend(records);
    }
    all
}

/// Every file under `dir` as if written three days ago.
fn age_outputs(dir: &Path) {
    let old = std::time::SystemTime::now() - std::time::Duration::from_secs(3 * 86400);
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                std::fs::File::options().write(true).open(&path).unwrap().set_modified(old).unwrap();
            }
        }
    }
}

#[test]
fn every_record_body_is_written_as_before() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/ledger_bodies.jsonl");
    let got = every_kind_of_record();
    let text = got.iter().map(|l| format!("{l}\n")).collect::<String>();
    if std::env::var_os("FLAT360_BLESS").is_some() {
        std::fs::write(&fixture, &text).unwrap();
    }
    let kinds: std::collections::BTreeSet<String> = got
        .iter()
        .filter(|l| !l.starts_with('#'))
        .map(|l| serde_json::from_str::<Value>(l).unwrap()["kind"].as_str().unwrap().to_string())
        .collect();
    for k in [
        "start",
        "input",
        "frame",
        "output",
        "extract",
        "measure",
        "error",
        "recovery",
        "retired",
        "duplicate",
        "superseded",
        "processed",
        "failed",
        "config",
        "rotation",
        "checkpoint",
        "stop",
    ] {
        assert!(kinds.contains(k), "the scenario wrote no {k} record: {kinds:?}");
    }
    let want = std::fs::read_to_string(&fixture).expect("tests/fixtures/ledger_bodies.jsonl");
    let want: Vec<&str> = want.lines().collect();
    for (n, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g, w, "line {} of the fixture differs", n + 1);
    }
    assert_eq!(got.len(), want.len(), "as many records as the fixture");
}
