//! Evidence that survives an opposing expert (issue 13): a case folder verifies after it is
//! moved (paths inside it are relative, `--root` re-bases the rest), a recorded output is
//! never overwritten, the frames of a recording are committed per recording and any single
//! frame's hash is proven against FFmpeg's own decode, and `verify` checks each frames record
//! against its sidecar. Both verifiers (flat360 and scripts/verify_ledger.py) agree.

mod common;

use common::forge;
use common::{run, run_ok, tempdir};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn python(args: &[&str]) -> Output {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py");
    Command::new("/usr/bin/python3").arg(script).args(args).output().expect("python3")
}

fn ffmpeg(args: &[&str]) {
    let st = Command::new("ffmpeg").args(["-v", "error", "-y"]).args(args).status().expect("ffmpeg");
    assert!(st.success(), "ffmpeg {args:?}");
}

/// A 12-frame H.264 clip of a rotating synthetic panorama.
fn clip(dir: &Path, name: &str) -> PathBuf {
    let eq = dir.join(format!("{name}.png"));
    run_ok(&["synth", "-o", s(&eq), "--size", "320x160", "--supersample", "1"]);
    let out = dir.join(name);
    ffmpeg(&[
        "-loop",
        "1",
        "-framerate",
        "30",
        "-i",
        s(&eq),
        "-vf",
        "scroll=horizontal=0.01,format=yuv420p",
        "-frames:v",
        "12",
        "-c:v",
        "libx264",
        "-g",
        "6",
        s(&out),
    ]);
    std::fs::remove_file(&eq).unwrap();
    out
}

/// FFmpeg's SHA-256 of each frame decoded to yuv420p (the `framehash` muxer: header lines
/// start with `#`, then `stream, dts, pts, duration, size, hash` per frame).
fn ffmpeg_frame_hashes(video: &Path) -> Vec<String> {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-i", s(video), "-f", "framehash", "-hash", "sha256", "-pix_fmt", "yuv420p", "-"])
        .output()
        .expect("ffmpeg");
    assert!(out.status.success(), "{}", stderr(&out));
    stdout(&out)
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.rsplit(',').next().unwrap().trim().to_string())
        .collect()
}

fn records(ledger: &Path) -> Vec<serde_json::Value> {
    forge::lines(ledger).iter().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn flatten_still(input: &Path, out: &Path, az: &str, ledger: &Path, key: &Path) -> Output {
    run(&[
        "flatten",
        s(input),
        "-o",
        s(out),
        "--azimuth",
        az,
        "--size",
        "96x64",
        "--ledger",
        s(ledger),
        "--signing-key",
        s(key),
    ])
}

/// Case 4: a case folder is handed over. Inputs and outputs inside the ledger's folder are
/// recorded relative to it (with the original absolute path as information); an input that
/// lived elsewhere is found under `--root`. Tampering in the moved folder is still caught.
#[test]
fn a_case_folder_verifies_after_it_is_moved_and_root_rebases_the_rest() {
    let top = tempdir();
    let case = top.path().join("case");
    let outside = top.path().join("cctv");
    std::fs::create_dir_all(case.join("evidence")).unwrap();
    std::fs::create_dir_all(&outside).unwrap();
    let key = top.path().join("key");
    run_ok(&["keygen", s(&key)]);
    let pubkey = format!("{}.pub", key.display());
    let inside = case.join("evidence/in.png");
    run_ok(&["synth", "-o", s(&inside), "--size", "256x128", "--supersample", "1"]);
    let far = outside.join("cam1.png");
    run_ok(&["synth", "-o", s(&far), "--size", "256x128", "--supersample", "1", "--camera-height", "140"]);
    let video = clip(&case.join("evidence"), "clip.mp4");
    let ledger = case.join("ledger.jsonl");
    std::fs::create_dir_all(case.join("out")).unwrap();
    let o = flatten_still(&inside, &case.join("out/a.png"), "0", &ledger, &key);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = flatten_still(&far, &case.join("out/b.png"), "90", &ledger, &key);
    assert!(o.status.success(), "{}", stderr(&o));
    // A video, as stills (recipes that --reproduce re-renders) and with its frames sidecar.
    run_ok(&[
        "flatten",
        s(&video),
        "-o",
        s(&case.join("out/v_%03d.png")),
        "--size",
        "64x48",
        "--every",
        "4",
        "-q",
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&key),
    ]);
    run_ok(&["verify", s(&ledger), "--public-key", &pubkey, "--reproduce"]);

    // Handed over: the case folder moves, the outside recording goes to the examiner's disk.
    let moved = top.path().join("handed over");
    std::fs::rename(&case, &moved).unwrap();
    let disk = top.path().join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    std::fs::rename(&outside, disk.join("cctv")).unwrap();
    let ml = moved.join("ledger.jsonl");
    // Without --root the outside input is missing, and the error says what to do.
    let o = run(&["verify", s(&ml), "--public-key", &pubkey]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains(far.to_str().unwrap()) && e.contains("--root"), "{e}");
    assert!(!python(&[s(&ml), "--public-key", &pubkey]).status.success());
    // With --root everything verifies and is re-created bit for bit.
    let ok = run_ok(&["verify", s(&ml), "--public-key", &pubkey, "--root", s(&disk), "--reproduce"]);
    let text = stdout(&ok);
    assert!(text.contains("outputs re-created bit for bit"), "{text}");
    let py = python(&[s(&ml), "--public-key", &pubkey, "--root", s(&disk)]);
    assert!(py.status.success(), "independent verifier: {}", stderr(&py));

    // Tampering in the moved case is caught, naming the file where it is now.
    let a = moved.join("out/a.png");
    let saved = std::fs::read(&a).unwrap();
    let mut changed = saved.clone();
    let n = changed.len() / 2;
    changed[n] ^= 1;
    std::fs::write(&a, &changed).unwrap();
    let o = run(&["verify", s(&ml), "--root", s(&disk)]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains(&format!("output {}: SHA-256 does not match", a.display())), "{}", stderr(&o));
    assert!(!python(&[s(&ml), "--root", s(&disk)]).status.success());
    std::fs::write(&a, &saved).unwrap();
    // A replaced input under --root is caught too.
    let moved_far = disk.join("cctv/cam1.png");
    let far_bytes = std::fs::read(&moved_far).unwrap();
    run_ok(&["synth", "-o", s(&moved_far), "--size", "256x128", "--supersample", "1"]);
    let o = run(&["verify", s(&ml), "--root", s(&disk)]);
    assert!(stderr(&o).contains("replaced or altered"), "{}", stderr(&o));
    assert!(!python(&[s(&ml), "--root", s(&disk)]).status.success());
    std::fs::write(&moved_far, &far_bytes).unwrap();
    run_ok(&["verify", s(&ml), "--public-key", &pubkey, "--root", s(&disk)]);

    // What the records say: relative inside, absolute outside, the original kept.
    let recs = records(&ml);
    let inputs: Vec<&serde_json::Value> = recs.iter().filter(|r| r["kind"] == "input").map(|r| &r["body"]).collect();
    assert_eq!(inputs[0]["path"], "evidence/in.png", "{}", inputs[0]);
    assert_eq!(inputs[0]["abs_path"], inside.to_str().unwrap());
    assert_eq!(inputs[1]["path"], far.to_str().unwrap());
    assert_eq!(inputs[2]["path"], "evidence/clip.mp4");
    let outputs: Vec<&serde_json::Value> = recs.iter().filter(|r| r["kind"] == "output").map(|r| &r["body"]).collect();
    assert_eq!(outputs[0]["path"], "out/a.png");
    assert_eq!(outputs[0]["abs_path"], case.join("out/a.png").to_str().unwrap());
    for o in &outputs {
        let p = o["path"].as_str().unwrap();
        assert!(!p.starts_with('/'), "an output inside the case recorded as {p}");
        if let Some(r) = o.get("recipe") {
            let p = r["input"]["path"].as_str().unwrap();
            assert!(p == "evidence/in.png" || p == "evidence/clip.mp4" || p == far.to_str().unwrap(), "{p}");
        }
    }
    let frames = outputs.iter().find(|o| o["view"] == "frame hashes").expect("a frames record");
    assert_eq!(frames["frames"]["input"], "evidence/clip.mp4");
    // A writer opening the moved ledger records relative paths against its new folder.
    let o = flatten_still(&moved.join("evidence/in.png"), &moved.join("out/c.png"), "45", &ml, &key);
    assert!(o.status.success(), "{}", stderr(&o));
    let last_output = records(&ml).into_iter().rev().find(|r| r["kind"] == "output").unwrap();
    assert_eq!(last_output["body"]["path"], "out/c.png");
    run_ok(&["verify", s(&ml), "--public-key", &pubkey, "--root", s(&disk), "--reproduce"]);
}

/// Case 5: a second write to a recorded path is refused with one line naming the path and
/// the record that holds it, unless the bytes are the same; the ledger always verifies.
#[test]
fn a_recorded_output_is_never_overwritten() {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", s(&p("key"))]);
    let pubkey = format!("{}.pub", p("key").display());
    run_ok(&["synth", "-o", s(&p("eq.png")), "--size", "256x128", "--supersample", "1"]);
    let ledger = p("ledger.jsonl");
    let out = p("same.png");
    let o = flatten_still(&p("eq.png"), &out, "0", &ledger, &p("key"));
    assert!(o.status.success(), "{}", stderr(&o));
    let first = std::fs::read(&out).unwrap();
    let first_seq = records(&ledger).iter().find(|r| r["kind"] == "output").unwrap()["seq"].as_u64().unwrap();

    // Another azimuth, the same name: refused by the second process.
    let o = flatten_still(&p("eq.png"), &out, "120", &ledger, &p("key"));
    assert!(!o.status.success(), "the second write was accepted");
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains(out.to_str().unwrap()) && e.contains(&format!("record {first_seq}")), "{e}");
    assert_eq!(std::fs::read(&out).unwrap(), first, "the recorded output changed");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp."))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    run_ok(&["verify", s(&ledger), "--public-key", &pubkey, "--reproduce"]);
    assert!(python(&[s(&ledger), "--public-key", &pubkey]).status.success());

    // The same bytes again: accepted, nothing rewritten, the new record names the first.
    let mtime = std::fs::metadata(&out).unwrap().modified().unwrap();
    let o = flatten_still(&p("eq.png"), &out, "0", &ledger, &p("key"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::metadata(&out).unwrap().modified().unwrap(), mtime, "an identical output was rewritten");
    let last = records(&ledger).into_iter().rev().find(|r| r["kind"] == "output").unwrap();
    assert_eq!(last["body"]["same_as"], first_seq, "{last}");
    run_ok(&["verify", s(&ledger), "--public-key", &pubkey, "--reproduce"]);

    // A video output through the ledger's writer thread: refused the same way.
    let video = clip(dir.path(), "clip.mp4");
    let mp4 = p("view.mp4");
    let flat_video = |az: &str| {
        run(&[
            "flatten",
            s(&video),
            "-o",
            s(&mp4),
            "--azimuth",
            az,
            "--size",
            "64x48",
            "-q",
            "--ledger",
            s(&ledger),
            "--signing-key",
            s(&p("key")),
        ])
    };
    let o = flat_video("0");
    assert!(o.status.success(), "{}", stderr(&o));
    let saved = std::fs::read(&mp4).unwrap();
    let o = flat_video("90");
    assert!(!o.status.success(), "the second video write was accepted");
    let e = stderr(&o);
    assert!(e.contains(mp4.to_str().unwrap()) && e.contains("record "), "{e}");
    assert_eq!(std::fs::read(&mp4).unwrap(), saved, "the recorded video changed");
    run_ok(&["verify", s(&ledger), "--public-key", &pubkey]);
    assert!(python(&[s(&ledger), "--public-key", &pubkey]).status.success());
}

/// Case 5 through the library: the index of recorded outputs is built when a ledger is
/// opened, and holds for `Ledger::publish` and for the writer thread's `publish_file`.
#[test]
fn the_library_refuses_a_second_write_to_a_recorded_path_across_sessions() {
    use flat360::provenance::body::Output;
    use flat360::provenance::{Ledger, LedgerWriter};
    let dir = tempdir();
    let ledger = dir.path().join("l.jsonl");
    let out = dir.path().join("o.bin");
    let (mut l, _) = Ledger::open(&ledger, None).unwrap();
    let seq = l.publish(&out, b"first", Output::of_view("t")).unwrap();
    let e = l.publish(&out, b"second", Output::of_view("t")).unwrap_err().to_string();
    assert!(e.contains(&format!("record {seq}")) && e.contains(out.to_str().unwrap()), "{e}");
    l.publish(&out, b"first", Output::of_view("t")).unwrap();
    l.close().unwrap();
    let (l, _) = Ledger::open(&ledger, None).unwrap();
    let w = LedgerWriter::spawn(l);
    let c = w.client();
    let e = c.publish(&out, b"third", Output::of_view("t")).unwrap_err().to_string();
    assert!(e.contains(&format!("record {seq}")), "{e}");
    let tmp = dir.path().join("o.bin.part");
    std::fs::write(&tmp, b"fourth").unwrap();
    assert!(c.publish_file(&out, &tmp, Output::of_view("t")).is_err());
    assert!(!tmp.exists(), "the refused temporary file was left behind");
    std::fs::write(&tmp, b"first").unwrap();
    c.publish_file(&out, &tmp, Output::of_view("t")).unwrap();
    assert!(!tmp.exists());
    c.publish(&dir.path().join("p.bin"), b"new", Output::of_view("t")).unwrap();
    w.close().unwrap();
    assert_eq!(std::fs::read(&out).unwrap(), b"first");
    flat360::provenance::verify(&ledger, &Default::default(), None).unwrap();
    // A retired output (deleted past its retention) frees its path for a new file.
    let (mut l, _) = Ledger::open(&ledger, None).unwrap();
    let paths = vec![flat360::provenance::RecordedPath::given(&out)];
    l.append(flat360::provenance::body::Retired { paths, reason: "retention".into() }).unwrap();
    std::fs::remove_file(&out).unwrap();
    l.publish(&out, b"after retirement", Output::of_view("t")).unwrap();
    l.close().unwrap();
    let text = std::fs::read_to_string(&ledger).unwrap();
    assert!(text.contains("\"paths\":[\"o.bin\"]"), "the retired path is not in recorded form");
    flat360::provenance::verify(&ledger, &Default::default(), None).unwrap();
    let py = python(&[s(&ledger)]);
    assert!(py.status.success(), "independent verifier: {}", stderr(&py));
}

/// Case 6: one frame's hash is proven (frame level: its Merkle path in the frames record's
/// root; record level: that record in a signed checkpoint) and equals FFmpeg's own SHA-256 of
/// the frame decoded to yuv420p. Both checkers agree; a forged proof fails both.
#[test]
fn a_single_frames_hash_is_proven_and_equals_ffmpegs_decode() {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    run_ok(&["keygen", s(&p("key"))]);
    let pubkey = format!("{}.pub", p("key").display());
    let video = clip(dir.path(), "clip.mp4");
    let ledger = p("case/ledger.jsonl");
    std::fs::create_dir_all(p("case")).unwrap();
    run_ok(&[
        "flatten",
        s(&video),
        "-o",
        s(&p("case/view.mp4")),
        "--size",
        "64x48",
        "-q",
        "--ledger",
        s(&ledger),
        "--signing-key",
        s(&p("key")),
    ]);
    let recs = records(&ledger);
    assert!(!recs.iter().any(|r| r["kind"] == "frame"), "per-frame records are back");
    let expect = ffmpeg_frame_hashes(&video);
    assert_eq!(expect.len(), 12);
    let sha = flat360::provenance::record::sha256_file(&video).unwrap().0;
    for (frame, by) in [(0usize, s(&video).to_string()), (5, sha.clone()), (11, "clip.mp4".to_string())] {
        let proof = p(&format!("proof-{frame}.json"));
        run_ok(&["ledger", "prove", s(&ledger), "--input", &by, "--frame", &frame.to_string(), "-o", s(&proof)]);
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&proof).unwrap()).unwrap();
        assert_eq!(doc["format"], "flat360-frame-proof-v1");
        assert_eq!(doc["frame"]["index"], frame);
        assert_eq!(doc["frame"]["sha256"], expect[frame].as_str(), "frame {frame}");
        let ok = run_ok(&["ledger", "check-proof", s(&proof), "--public-key", &pubkey]);
        let text = stdout(&ok);
        assert!(text.contains(&expect[frame]) && text.contains("signature verifies"), "{text}");
        let py = python(&["--check-proof", s(&proof), "--public-key", &pubkey]);
        assert!(py.status.success(), "verify_ledger.py --check-proof: {}", stderr(&py));
        assert!(stdout(&py).contains(&expect[frame]), "{}", stdout(&py));
        // A forged frame hash, a forged position and a forged path fail both checkers.
        let other = if frame == 0 { 1 } else { 0 };
        let forgeries = [
            ("sha256", serde_json::json!(expect[other])),
            ("index", serde_json::json!(other)),
            ("audit_path", serde_json::json!(["00".repeat(32)])),
        ];
        for (member, value) in forgeries {
            let mut bad = doc.clone();
            if member == "audit_path" {
                bad["audit_path"] = value;
            } else {
                bad["frame"][member] = value;
            }
            let f = p("forged.json");
            std::fs::write(&f, bad.to_string()).unwrap();
            let o = run(&["ledger", "check-proof", s(&f), "--public-key", &pubkey]);
            assert!(!o.status.success(), "forged {member} accepted: {}", stdout(&o));
            assert_eq!(stderr(&o).lines().count(), 1, "{}", stderr(&o));
            assert!(!python(&["--check-proof", s(&f), "--public-key", &pubkey]).status.success(), "{member}");
        }
    }
    // A frame past the end and an unknown input are one-line errors.
    for (by, frame, expect) in [(sha.as_str(), "12", "frame 12"), ("nothing.mp4", "0", "nothing.mp4")] {
        let o = run(&["ledger", "prove", s(&ledger), "--input", by, "--frame", frame]);
        assert!(!o.status.success());
        assert_eq!(stderr(&o).lines().count(), 1, "{}", stderr(&o));
        assert!(stderr(&o).contains(expect), "{}", stderr(&o));
    }
}

/// Case 6: `verify` recomputes each frames record from its sidecar: the line count, the
/// indices first..=last and the Merkle root. A forger who edits the sidecar and reseals the
/// ledger (recording the edited sidecar's SHA-256) is caught even without a key.
#[test]
fn verify_checks_each_frames_record_against_its_sidecar() {
    let dir = tempdir();
    let p = |n: &str| dir.path().join(n);
    let video = clip(dir.path(), "clip.mp4");
    let ledger = p("ledger.jsonl");
    run_ok(&["flatten", s(&video), "-o", s(&p("view.mp4")), "--size", "64x48", "-q", "--ledger", s(&ledger)]);
    run_ok(&["verify", s(&ledger)]);
    let lines = forge::lines(&ledger);
    let recs = forge::split(&lines);
    let at = recs.iter().position(|r| r.kind == "output" && r.body.contains("\"frame hashes\"")).unwrap();
    let body: serde_json::Value = serde_json::from_str(&recs[at].body).unwrap();
    let sidecar = {
        let rel = body["path"].as_str().unwrap();
        let p = Path::new(rel);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            dir.path().join(p)
        }
    };
    let original = std::fs::read_to_string(&sidecar).unwrap();
    let sidecar_lines: Vec<&str> = original.lines().collect();
    assert_eq!(sidecar_lines.len(), 13, "a header and 12 frames");
    let one_hash_changed = {
        let mut l: Vec<String> = sidecar_lines.iter().map(|s| s.to_string()).collect();
        let h = l[3].rsplit(' ').next().unwrap().to_string();
        l[3] = l[3].replace(&h, &"ab".repeat(32));
        l.join("\n") + "\n"
    };
    let one_dropped = {
        let mut l: Vec<&str> = sidecar_lines.clone();
        l.remove(4);
        l.join("\n") + "\n"
    };
    let swapped = {
        let mut l: Vec<&str> = sidecar_lines.clone();
        l.swap(2, 3);
        l.join("\n") + "\n"
    };
    let seq = at.to_string();
    for (name, text, expect) in [
        ("a frame's hash changed", one_hash_changed, "merkle_root"),
        ("a frame dropped", one_dropped, "count"),
        ("two frames swapped", swapped, "index"),
    ] {
        std::fs::write(&sidecar, &text).unwrap();
        let mut forged = recs.clone();
        let mut b = body.clone();
        b["sha256"] = serde_json::json!(flat360::provenance::record::sha256_hex(text.as_bytes()));
        b["size"] = serde_json::json!(text.len());
        forged[at].body = b.to_string();
        let t = p("forged.jsonl");
        forge::write_lines(&t, &forge::reseal(&forged, None));
        let o = run(&["verify", s(&t)]);
        assert!(!o.status.success(), "{name}: verify passed");
        let e = stderr(&o);
        assert_eq!(e.lines().count(), 1, "{e}");
        assert!(e.contains(&format!("record {seq}")) && e.contains(expect), "{name}: {e}");
        let py = python(&[s(&t)]);
        assert!(!py.status.success(), "{name}: verify_ledger.py passed");
        assert!(stderr(&py).contains(&format!("record {seq}")), "{name}: {}", stderr(&py));
    }
    std::fs::write(&sidecar, &original).unwrap();
    run_ok(&["verify", s(&ledger)]);
    assert!(python(&[s(&ledger)]).status.success());
}

/// A file name that is not UTF-8 is recorded without loss (`path_bytes`, docs/ledger.md
/// "Paths"): the ledger verifies, the output is re-created, and the independent verifier
/// agrees; a lossy name would never verify.
#[test]
fn names_that_are_not_utf8_are_recorded_without_loss() {
    use std::ffi::OsStr;
    use std::os::unix::ffi::OsStrExt;
    let dir = tempdir();
    let input = dir.path().join(OsStr::from_bytes(b"bad\xff.png"));
    let output = dir.path().join(OsStr::from_bytes(b"out\xfe.png"));
    let eq = dir.path().join("eq.png");
    run_ok(&["synth", "-o", s(&eq), "--size", "256x128", "--supersample", "1"]);
    std::fs::rename(&eq, &input).unwrap();
    let ledger = dir.path().join("ledger.jsonl");
    let o = common::bin()
        .arg("flatten")
        .arg(&input)
        .arg("-o")
        .arg(&output)
        .args(["--size", "64x48", "--ledger", s(&ledger)])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(output.exists());
    let ok = run_ok(&["verify", s(&ledger), "--reproduce"]);
    assert!(stdout(&ok).contains("1 outputs re-created"), "{}", stdout(&ok));
    let py = python(&[s(&ledger)]);
    assert!(py.status.success(), "independent verifier: {}", stderr(&py));
    let recs = records(&ledger);
    let input_rec = recs.iter().find(|r| r["kind"] == "input").unwrap();
    assert_eq!(input_rec["body"]["path_bytes"], hex::encode(b"bad\xff.png"), "{input_rec}");
    // Renamed to the lossy name, the recorded file is missing: verify says so.
    let lossy = dir.path().join(String::from_utf8_lossy(b"bad\xff.png").as_ref());
    std::fs::rename(&input, &lossy).unwrap();
    assert!(!run(&["verify", s(&ledger)]).status.success());
    assert!(!python(&[s(&ledger)]).status.success());
}

/// A live source drops frames behind a slow stage: the indices of its frames record increase
/// with gaps. Both verifiers accept that; a frame proof fixes the frame's hash and its place
/// among the committed frames (and says the index is the sidecar's), and a dropped frame
/// cannot be proven.
#[test]
fn frames_dropped_by_a_live_source_verify_and_prove_with_a_note() {
    use flat360::provenance::merkle::{leaf_hash, root};
    use flat360::provenance::record::sha256_hex;
    use flat360::provenance::Ledger;
    use serde_json::json;
    let dir = tempdir();
    let ledger = dir.path().join("ledger.jsonl");
    let rec = dir.path().join("rec.mp4");
    std::fs::write(&rec, b"a recording").unwrap();
    let indices = [0u64, 1, 2, 5, 6];
    let hashes: Vec<String> = indices.iter().map(|i| sha256_hex(format!("frame {i}").as_bytes())).collect();
    let leaves: Vec<[u8; 32]> = hashes.iter().map(|h| leaf_hash(&hex::decode(h).unwrap())).collect();
    let mut sidecar = String::from("# flat360 frames 1: index pts sha256\n");
    for (i, h) in indices.iter().zip(&hashes) {
        sidecar.push_str(&format!("{i} - {h}\n"));
    }
    std::fs::create_dir_all(dir.path().join("ledger.jsonl.frames")).unwrap();
    let (mut l, _) = Ledger::open(&ledger, None).unwrap();
    let (_, sha) = l.record_input(&rec, "run").unwrap();
    l.publish(
        &dir.path().join("ledger.jsonl.frames/rec.mp4.000000000.frames"),
        sidecar.as_bytes(),
        serde_json::from_value(json!({ "view": "frame hashes", "frames": {
            "input": rec.to_str().unwrap(), "first": 0, "last": 6, "count": 5,
            "merkle_root": hex::encode(root(&leaves)), "tree": "rfc6962-sha256", "leaf": "…",
            "width": 2, "height": 2, "pixel_format": "yuv420p", "time_base": "1/30" } }))
        .unwrap(),
    )
    .unwrap();
    l.close().unwrap();
    let ok = run_ok(&["verify", s(&ledger)]);
    assert!(stdout(&ok).contains("5 frames in 1 frames records"), "{}", stdout(&ok));
    assert!(python(&[s(&ledger)]).status.success());
    let proof = dir.path().join("p.json");
    run_ok(&["ledger", "prove", s(&ledger), "--input", &sha, "--frame", "5", "-o", s(&proof)]);
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&proof).unwrap()).unwrap();
    assert_eq!(doc["leaf_index"], 3);
    assert_eq!(doc["frame"]["sha256"], hashes[3].as_str());
    let out = run_ok(&["ledger", "check-proof", s(&proof)]);
    assert!(stdout(&out).contains(&hashes[3]) && stdout(&out).contains("dropped"), "{}", stdout(&out));
    let py = python(&["--check-proof", s(&proof)]);
    assert!(py.status.success() && stdout(&py).contains("dropped"), "{}{}", stdout(&py), stderr(&py));
    // The place bounds the index: leaf 3 cannot be frame 2 (three frames come before it).
    let mut bad = doc.clone();
    bad["frame"]["index"] = json!(2);
    std::fs::write(&proof, bad.to_string()).unwrap();
    assert!(!run(&["ledger", "check-proof", s(&proof)]).status.success());
    assert!(!python(&["--check-proof", s(&proof)]).status.success());
    let o = run(&["ledger", "prove", s(&ledger), "--input", "rec.mp4", "--frame", "3"]);
    assert!(!o.status.success() && stderr(&o).contains("dropped"), "{}", stderr(&o));
}
