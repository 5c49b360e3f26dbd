//! Frame proofs cannot be spliced (#27, finding 5): a proof of a frame of recording Y joined
//! with the input record of recording X — another version of the same file name in the same
//! ledger, or a recording of another ledger signed by the same key — is refused by
//! `ledger check-proof` and by the independent verifier, with and without trusted keys; the
//! genuine proofs pass.

mod common;

use common::serve_kit::{ffmpeg, fixture};
use common::{run, run_ok};
use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn python_check(proof: &Path, key: Option<&Path>) -> std::process::Output {
    let mut c = Command::new("/usr/bin/python3");
    c.arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py")).arg("--check-proof").arg(proof);
    if let Some(k) = key {
        c.arg("--public-key").arg(k);
    }
    c.output().expect("python3")
}

/// Flattens `clip` into `ledger` (input, frames record, outputs), signed with `key`.
fn record(clip: &Path, config: &Path, out: &Path, ledger: &Path, key: &Path) {
    run_ok(&[
        "flatten",
        s(clip),
        "--config",
        s(config),
        "--camera",
        "room",
        "--out",
        s(out),
        "--ledger",
        s(ledger),
        "--signing-key",
        s(key),
    ]);
}

fn prove(ledger: &Path, input: &str, frame: u64, out: &Path) -> Value {
    run_ok(&["ledger", "prove", s(ledger), "--input", input, "--frame", &frame.to_string(), "-o", s(out)]);
    serde_json::from_slice(&std::fs::read(out).unwrap()).unwrap()
}

/// Both checkers on `proof`, with and without the trusted key: all four must agree.
fn checked(proof: &Path, key_pub: &Path) -> [bool; 4] {
    let flat = |k: Option<&Path>| {
        let mut args = vec!["ledger", "check-proof", s(proof)];
        if let Some(k) = k {
            args.extend(["--public-key", s(k)]);
        }
        run(&args).status.success()
    };
    [
        flat(None),
        flat(Some(key_pub)),
        python_check(proof, None).status.success(),
        python_check(proof, Some(key_pub)).status.success(),
    ]
}

#[test]
fn a_frame_proof_joined_with_another_recordings_input_is_refused() {
    let f = fixture();
    let d = f.dir.path();
    let key = d.join("lab.key");
    run_ok(&["keygen", s(&key)]);
    let key_pub = d.join("lab.key.pub");
    // Recording X at clip.mp4, then recording Y replacing it under the same name.
    let ledger = d.join("case/ledger.jsonl");
    let clip = d.join("case/clip.mp4");
    std::fs::create_dir_all(d.join("case")).unwrap();
    std::fs::copy(&f.clip, &clip).unwrap();
    let x_sha = flat360::provenance::record::sha256_file(&clip).unwrap().0;
    record(&clip, &f.config, &d.join("case/out-x"), &ledger, &key);
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=s=1024x512:r=10",
        "-frames:v",
        "20",
        "-c:v",
        "libx264",
        "-threads",
        "1",
        "-pix_fmt",
        "yuv420p",
        s(&d.join("y.mp4")),
    ]);
    std::fs::copy(d.join("y.mp4"), &clip).unwrap();
    let y_sha = flat360::provenance::record::sha256_file(&clip).unwrap().0;
    assert_ne!(x_sha, y_sha);
    record(&clip, &f.config, &d.join("case/out-y"), &ledger, &key);

    let px = d.join("x3.json");
    let py = d.join("y3.json");
    let x = prove(&ledger, &x_sha, 3, &px);
    let y = prove(&ledger, &y_sha, 3, &py);
    assert_eq!(checked(&px, &key_pub), [true; 4], "the genuine proof of X's frame 3");
    assert_eq!(checked(&py, &key_pub), [true; 4], "the genuine proof of Y's frame 3");
    assert_ne!(x["frame"]["sha256"], y["frame"]["sha256"], "the recordings differ at frame 3");
    let frames_y: Value =
        flat360::provenance::record::parse(y["frames_record"]["record"].as_str().unwrap()).map(|r| r.body).unwrap();
    assert_eq!(frames_y["frames"]["input_sha256"], Value::from(y_sha.clone()), "the frames record names its content");

    // Y's frame with X's input record: "frame 3 of clip.mp4 (SHA-256 X) has Y's hash".
    let mut spliced = y.clone();
    spliced["input_record"] = x["input_record"].clone();
    let sp = d.join("spliced.json");
    std::fs::write(&sp, serde_json::to_vec(&spliced).unwrap()).unwrap();
    assert_eq!(checked(&sp, &key_pub), [false; 4], "a splice of two versions of one name is refused");
    let out = run(&["ledger", "check-proof", s(&sp), "--public-key", s(&key_pub)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("SHA-256") && err.contains("input_record"), "{err}");

    // Y's frame with the input record of a recording of another ledger signed by the same key.
    let other = d.join("other/ledger.jsonl");
    std::fs::create_dir_all(d.join("other")).unwrap();
    std::fs::copy(d.join("y.mp4"), d.join("other/clip.mp4")).unwrap();
    record(&d.join("other/clip.mp4"), &f.config, &d.join("other/out"), &other, &key);
    let po = d.join("o3.json");
    let o = prove(&other, &y_sha, 3, &po);
    assert_eq!(checked(&po, &key_pub), [true; 4]);
    let mut joined = y.clone();
    joined["input_record"] = o["input_record"].clone();
    let jp = d.join("joined.json");
    std::fs::write(&jp, serde_json::to_vec(&joined).unwrap()).unwrap();
    assert_eq!(checked(&jp, &key_pub), [false; 4], "records of two ledgers are refused, though one key signed both");
    let out = run(&["ledger", "check-proof", s(&jp)]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("different checkpoints"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
