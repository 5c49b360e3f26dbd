//! The daemon keeps what it recorded (issue 14, cases 1, 4, 5, 8, 10, 13 and the empty
//! ledger): a full disk pauses it without breaking the ledger, a recording replaced under its
//! name is recorded as a new version, a view changed after an interrupted run writes new
//! names, names that are not UTF-8 are kept, retention deletes only outputs, and `verify`
//! reads only regular files. Each was seen to lose evidence or break the ledger before.

mod common;

use common::{run, run_ok, tempdir};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn python(args: &[&str]) -> std::process::Output {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py");
    Command::new("/usr/bin/python3").arg(script).args(args).output().expect("python3")
}

fn records(ledger: &Path) -> Vec<Value> {
    std::fs::read_to_string(ledger).unwrap_or_default().lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
}

fn count(ledger: &Path, kind: &str) -> usize {
    records(ledger).iter().filter(|r| r["kind"] == kind).count()
}

fn wait_for(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(t.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// An H.264 clip of `frames` frames of FFmpeg's `testsrc` at `size`, shifted by `seed` so
/// that clips of different seeds differ.
fn clip(path: &Path, frames: u32, size: &str, seed: u32) -> PathBuf {
    lavfi_clip(path, frames, &format!("testsrc=size={size}:rate=30,hue=h={seed}"))
}

/// An H.264 clip of `frames` frames of the FFmpeg source graph `graph`.
fn lavfi_clip(path: &Path, frames: u32, graph: &str) -> PathBuf {
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i", graph])
        .args(["-frames:v", &frames.to_string(), "-pix_fmt", "yuv420p", "-c:v", "libx264", "-g", "10"])
        .arg(path)
        .status()
        .expect("ffmpeg (make test installs it)");
    assert!(st.success());
    path.to_path_buf()
}

/// A configuration of one watched camera `cam` over `watch`, with `views`.
fn config(root: &Path, ledger: &Path, out: &Path, watch: &Path, views: &str) -> PathBuf {
    let cfg = root.join("cameras.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nledger = \"{}\"\noutput_dir = \"{}\"\nsettle_seconds = 0.2\npoll_seconds = 0.1\n\
             [[camera]]\nname = \"cam\"\nprojection = \"equirect\"\nsource = {{ watch = \"{}\", pattern = \"*.mp4\" }}\n{views}",
            ledger.display(),
            out.display(),
            watch.display()
        ),
    )
    .unwrap();
    cfg
}

/// A watched camera in a fresh folder with one small view: the folder (kept alive by the
/// returned guard), the watch folder, the ledger, the output folder and the configuration.
struct Watched {
    _root: tempfile::TempDir,
    watch: PathBuf,
    ledger: PathBuf,
    out: PathBuf,
    cfg: PathBuf,
}

fn watched() -> Watched {
    let root = tempdir();
    let r = root.path();
    let (watch, ledger, out) = (r.join("rec"), r.join("ledger.jsonl"), r.join("out"));
    std::fs::create_dir_all(&watch).unwrap();
    let views = "[[camera.view]]\nname = \"front\"\nsize = [64, 48]\n";
    let cfg = config(r, &ledger, &out, &watch, views);
    Watched { _root: root, watch, ledger, out, cfg }
}

fn start(cfg: &Path, log: &Path) -> Child {
    common::bin()
        .args(["run", "--config", s(cfg)])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

fn term(mut child: Child) {
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let t = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            assert!(st.success(), "the daemon exited with {st}");
            return;
        }
        if t.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            panic!("the daemon did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Both verifiers accept the ledger.
fn both_verify(ledger: &Path) -> String {
    let ok = run_ok(&["verify", s(ledger)]);
    let py = python(&[s(ledger)]);
    assert!(py.status.success(), "verify_ledger.py: {}", String::from_utf8_lossy(&py.stderr));
    String::from_utf8_lossy(&ok.stdout).into_owned()
}

/// A small file system (tmpfs) mounted for one test and unmounted after it. Mounting needs
/// root, which `make test` has (CI runs as root).
struct SmallDisk {
    dir: PathBuf,
}

impl SmallDisk {
    fn mount(dir: &Path, bytes: u64) -> SmallDisk {
        std::fs::create_dir_all(dir).unwrap();
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes},mode=0755"), "flat360-test"])
            .arg(dir)
            .status()
            .expect("mount");
        assert!(st.success(), "mounting a {bytes}-byte tmpfs at {} needs root (make test runs as root)", dir.display());
        SmallDisk { dir: dir.to_path_buf() }
    }

    fn ballast(&self) -> PathBuf {
        self.dir.join("ballast")
    }

    /// Fills the disk, then frees `leave` bytes of it.
    fn fill(&self, leave: u64) {
        use std::io::Write;
        let mut f = std::fs::File::create(self.ballast()).unwrap();
        let chunk = vec![0u8; 64 * 1024];
        let mut written = 0u64;
        loop {
            match f.write(&chunk) {
                Ok(0) | Err(_) => break,
                Ok(n) => written += n as u64,
            }
        }
        f.set_len(written.saturating_sub(leave)).unwrap();
    }

    fn free(&self) {
        std::fs::remove_file(self.ballast()).unwrap();
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
    }
}

/// Case 1: writes that fail for lack of space leave no broken record: the ledger is cut back
/// to its last good record, and once space returns it goes on from there.
#[test]
fn a_full_disk_never_leaves_a_broken_record_in_the_ledger() {
    let root = tempdir();
    let disk = SmallDisk::mount(&root.path().join("disk"), 1 << 20);
    let ledger = disk.dir.join("ledger.jsonl");
    let (mut l, _) = flat360::provenance::Ledger::open(&ledger, None).unwrap();
    l.append_json(flat360::provenance::Kind::Error, json!({ "error": "before the disk filled" })).unwrap();
    l.commit().unwrap();
    disk.fill(0);
    let big = "x".repeat(40_000);
    for k in 0..4 {
        l.append_json(flat360::provenance::Kind::Error, json!({ "error": big, "attempt": k })).unwrap();
        let e = l.commit().expect_err("a write to a full disk succeeded");
        assert!(e.out_of_space(), "{e}");
        // While the disk is full the file holds only whole, good records.
        let v = run(&["verify", s(&ledger)]);
        assert!(v.status.success(), "attempt {k}: {}", String::from_utf8_lossy(&v.stderr));
    }
    disk.free();
    l.append_json(flat360::provenance::Kind::Error, json!({ "error": "after space returned" })).unwrap();
    l.commit().unwrap();
    l.close().unwrap();
    both_verify(&ledger);
    let errors: Vec<String> = records(&ledger)
        .iter()
        .filter(|r| r["kind"] == "error")
        .map(|r| r["body"]["error"].as_str().unwrap().chars().take(30).collect())
        .collect();
    assert_eq!(errors, ["before the disk filled", "after space returned"]);
}

/// Case 1: a recording whose outputs meet a full disk is paused (logged, counted), not set
/// aside as failed, and flattened once space returns; the ledger verifies throughout.
#[test]
fn a_full_disk_pauses_a_recording_until_space_returns() {
    let root = tempdir();
    let r = root.path();
    let disk = SmallDisk::mount(&r.join("disk"), 16 << 20);
    let (watch, src) = (r.join("rec"), r.join("src"));
    std::fs::create_dir_all(&watch).unwrap();
    std::fs::create_dir_all(&src).unwrap();
    let ledger = disk.dir.join("ledger.jsonl");
    let views = "[[camera.view]]\nname = \"front\"\nsize = [480, 360]\noutput = \"png\"\n\
                 [[camera.view]]\nname = \"back\"\nazimuth = 180.0\nsize = [480, 360]\noutput = \"mkv\"\n";
    let cfg = config(r, &ledger, &disk.dir.join("out"), &watch, views);
    // Noise, so that each still takes a few hundred kilobytes: far more than is left.
    let a = lavfi_clip(&src.join("a.mp4"), 40, "testsrc=size=640x320:rate=30,noise=alls=60:allf=t");
    let log = r.join("daemon.log");
    let daemon = start(&cfg, &log);
    wait_for("the daemon's start record", Duration::from_secs(20), || count(&ledger, "start") == 1);
    disk.fill(300_000);
    std::fs::copy(&a, watch.join("a.mp4")).unwrap();
    let paused = || std::fs::read_to_string(&log).unwrap_or_default().contains("no space left; paused");
    wait_for("the pause on a full disk", Duration::from_secs(60), paused);
    // The daemon is running: what a failed write left would stay, and keep the disk full.
    for view in ["front", "back"] {
        let debris: Vec<String> = std::fs::read_dir(disk.dir.join("out/cam").join(view))
            .map(|d| d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect())
            .unwrap_or_default();
        assert!(debris.iter().all(|n| !n.contains(".tmp.")), "{view}: {debris:?}");
    }
    let during = run(&["verify", s(&ledger)]);
    assert!(during.status.success(), "while full: {}", String::from_utf8_lossy(&during.stderr));
    assert_eq!(count(&ledger, "failed"), 0, "a full disk was recorded as the recording's failure");
    disk.free();
    wait_for("the recording flattened after space returned", Duration::from_secs(90), || {
        count(&ledger, "processed") == 1
    });
    term(daemon);
    both_verify(&ledger);
    assert_eq!(count(&ledger, "failed"), 0);
    let stills = std::fs::read_dir(disk.dir.join("out/cam/front")).unwrap().count();
    assert_eq!(stills, 40, "one still per frame");
    let videos = std::fs::read_dir(disk.dir.join("out/cam/back")).unwrap().count();
    assert!(videos >= 1, "the video view was written");
}

/// Case 5: a view changed between an interrupted run and the next writes its stills under
/// new names; the interrupted run's stills stay as recorded and the ledger verifies.
#[test]
fn a_view_changed_after_an_interrupted_run_gets_new_still_names() {
    let root = tempdir();
    let r = root.path();
    let (watch, src) = (r.join("rec"), r.join("src"));
    std::fs::create_dir_all(&watch).unwrap();
    std::fs::create_dir_all(&src).unwrap();
    let ledger = r.join("ledger.jsonl");
    let out = r.join("out");
    let view =
        |fov: u32| format!("[[camera.view]]\nname = \"front\"\nhfov = {fov}.0\nsize = [960, 720]\noutput = \"png\"\n");
    let cfg = config(r, &ledger, &out, &watch, &view(90));
    clip(&watch.join("long.mp4"), 600, "960x480", 0);
    let daemon = start(&cfg, &r.join("daemon.log"));
    let front = out.join("cam/front");
    wait_for("the first stills", Duration::from_secs(60), || {
        std::fs::read_dir(&front).map(|d| d.count() >= 3).unwrap_or(false)
    });
    term(daemon);
    assert_eq!(count(&ledger, "interrupted"), 1, "the run was not cut short: make the clip longer");
    let first: Vec<String> =
        std::fs::read_dir(&front).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    let cfg_text = std::fs::read_to_string(&cfg).unwrap().replace("hfov = 90.0", "hfov = 70.0");
    std::fs::write(&cfg, cfg_text).unwrap();
    run_ok(&["run", "--config", s(&cfg), "--once"]);
    assert_eq!(count(&ledger, "processed"), 1);
    assert_eq!(count(&ledger, "failed"), 0, "the changed view's stills met the old ones");
    let all: Vec<String> =
        std::fs::read_dir(&front).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    for f in &first {
        assert!(all.contains(f), "{f} of the interrupted run was replaced or removed");
    }
    assert_eq!(all.len(), first.len() + 600, "every frame of the new view under a new name");
    both_verify(&ledger);
}

/// Case 8: a watched recording whose name is not UTF-8 is recorded under its real bytes,
/// processed once, and the ledger verifies (and keeps verifying on the next run).
#[test]
fn a_watched_recording_named_in_bytes_that_are_not_utf8_is_kept() {
    use std::os::unix::ffi::OsStrExt;
    let Watched { watch, ledger, cfg, _root, .. } = watched();
    let name = std::ffi::OsStr::from_bytes(b"bad\xff.mp4");
    clip(&watch.join(name), 10, "320x160", 0);
    for _ in 0..2 {
        run_ok(&["run", "--config", s(&cfg), "--once"]);
    }
    assert_eq!(count(&ledger, "processed"), 1);
    assert_eq!(count(&ledger, "failed") + count(&ledger, "duplicate"), 0);
    let recs = records(&ledger);
    let input = recs.iter().find(|r| r["kind"] == "input").unwrap();
    let want = hex::encode(watch.join(name).as_os_str().as_bytes());
    assert_eq!(input["body"]["path_bytes"], want, "{input}");
    both_verify(&ledger);
}

/// Case 13: a recording replaced under the same name (a recorder that overwrites) is
/// recorded as superseding the old version, so both versions' records verify; a replacement
/// nobody recorded still fails, for both verifiers.
#[test]
fn a_recording_replaced_under_its_name_is_recorded_as_a_new_version() {
    let Watched { watch, ledger, cfg, _root, .. } = watched();
    let at = watch.join("lobby.mp4");
    clip(&at, 10, "320x160", 0);
    let first = flat360::provenance::record::sha256_file(&at).unwrap().0;
    run_ok(&["run", "--config", s(&cfg), "--once"]);
    clip(&at, 12, "320x160", 90);
    run_ok(&["run", "--config", s(&cfg), "--once"]);
    assert_eq!(count(&ledger, "processed"), 2);
    let recs = records(&ledger);
    let sup: Vec<&Value> = recs.iter().filter(|r| r["kind"] == "superseded").collect();
    assert_eq!(sup.len(), 1, "one supersession recorded");
    assert_eq!(sup[0]["body"]["previous_sha256"], first.as_str());
    let said = both_verify(&ledger);
    assert!(said.contains("superseded"), "{said}");
    let repro = run_ok(&["verify", s(&ledger), "--reproduce"]);
    assert!(
        String::from_utf8_lossy(&repro.stdout).contains("superseded"),
        "{}",
        String::from_utf8_lossy(&repro.stdout)
    );
    // Replaced again, with nobody recording it: that is tampering.
    clip(&at, 8, "320x160", 180);
    assert!(!run(&["verify", s(&ledger)]).status.success(), "an unrecorded replacement verified");
    assert!(!python(&[s(&ledger)]).status.success(), "verify_ledger.py accepted an unrecorded replacement");
}

/// Case 4: retention deletes only files the ledger records as outputs: a recording stored
/// under `output_dir` and an operator's notes stay, however old.
#[test]
fn retention_deletes_only_recorded_outputs() {
    let Watched { watch, ledger, out, cfg, _root } = watched();
    clip(&watch.join("a.mp4"), 10, "320x160", 0);
    run_ok(&["run", "--config", s(&cfg), "--once"]);
    std::fs::write(out.join("notes.txt"), "chain of custody notes").unwrap();
    std::fs::write(out.join("cam/front/kept-by-hand.png"), "an examiner's file").unwrap();
    clip(&out.join("original.mp4"), 5, "320x160", 30);
    let st = Command::new("sh")
        .arg("-c")
        .arg(format!("find '{}' -type f -exec touch -d '10 days ago' {{}} +", out.display()))
        .status()
        .unwrap();
    assert!(st.success());
    let text = std::fs::read_to_string(&cfg).unwrap().replacen("[daemon]\n", "[daemon]\nretention_days = 1.0\n", 1);
    std::fs::write(&cfg, text).unwrap();
    run_ok(&["run", "--config", s(&cfg), "--once"]);
    for kept in ["notes.txt", "cam/front/kept-by-hand.png", "original.mp4"] {
        assert!(out.join(kept).exists(), "retention deleted {kept}, which flat360 never wrote");
    }
    assert_eq!(std::fs::read_dir(out.join("cam/front")).unwrap().count(), 1, "the outputs were retired");
    let retired: Vec<Value> = records(&ledger).into_iter().filter(|r| r["kind"] == "retired").collect();
    let named = retired[0]["body"]["paths"].to_string();
    assert!(!named.contains("notes.txt") && !named.contains("original.mp4"), "{named}");
    both_verify(&ledger);
}

/// Case 10: a well-chained ledger naming `/dev/zero` (or a pipe) as an input makes neither
/// verifier hash forever: only regular files are read, at most their recorded size.
#[test]
fn a_ledger_naming_a_device_is_refused_at_once() {
    let root = tempdir();
    let ledger = root.path().join("hostile.jsonl");
    let (mut l, _) = flat360::provenance::Ledger::open(&ledger, None).unwrap();
    let zeros = flat360::provenance::record::sha256_hex(&[0u8; 1000]);
    l.append_json(
        flat360::provenance::Kind::Input,
        json!({ "path": "/dev/zero", "size": 1000, "sha256": zeros, "command": "flatten" }),
    )
    .unwrap();
    l.close().unwrap();
    let started = Instant::now();
    for (who, o) in
        [("verify", run(&["verify", s(&ledger), "--reproduce"])), ("verify_ledger.py", python(&[s(&ledger)]))]
    {
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{who} accepted /dev/zero as a recorded file");
        assert!(err.contains("not a regular file"), "{who}: {err}");
    }
    assert!(started.elapsed() < Duration::from_secs(20), "took {:?}", started.elapsed());
}

/// Case 14: an empty ledger is not a verified one.
#[test]
fn an_empty_ledger_does_not_verify() {
    let root = tempdir();
    let ledger = root.path().join("empty.jsonl");
    std::fs::write(&ledger, "").unwrap();
    let o = run(&["verify", s(&ledger)]);
    assert!(!o.status.success(), "an empty ledger verified: {}", String::from_utf8_lossy(&o.stdout));
    assert!(String::from_utf8_lossy(&o.stderr).contains("holds no record"));
    assert!(!python(&[s(&ledger)]).status.success(), "verify_ledger.py accepted an empty ledger");
}

/// Case 14: a video whose container asks for a rotation is flattened as coded, and the
/// rotation is recorded with every output (and said in the log), as `ffprobe` states it.
#[test]
fn a_display_rotation_is_recorded_with_the_outputs() {
    let root = tempdir();
    let r = root.path();
    let plain = clip(&r.join("plain.mp4"), 6, "640x320", 0);
    let turned = r.join("turned.mp4");
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(&plain)
        .args(["-c", "copy", "-metadata:s:v:0", "rotate=90"])
        .arg(&turned)
        .status()
        .unwrap();
    assert!(st.success());
    let ledger = r.join("ledger.jsonl");
    let o = run_ok(&["flatten", s(&turned), "-o", s(&r.join("v_%03d.png")), "--size", "64x48", "--ledger", s(&ledger)]);
    let logs = String::from_utf8_lossy(&o.stderr);
    assert!(logs.contains("rotat"), "{logs}");
    let outs: Vec<Value> = records(&ledger).into_iter().filter(|r| r["kind"] == "output").collect();
    assert!(!outs.is_empty());
    for o in outs.iter().filter(|o| o["body"]["view"] != "frame hashes") {
        assert_eq!(o["body"]["display_rotation"].as_f64(), Some(90.0), "{o}");
        assert_eq!(o["body"]["camera"]["width"], 640, "flattened as coded");
    }
    both_verify(&ledger);
}
