//! The daemon and the one-shot commands against hostile names, configurations and files
//! (issue 14): each case was seen to lose, overwrite or leak evidence before it was fixed.

mod common;

use common::{run, run_ok, tempdir};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A 30-frame H.264 clip of a synth panorama.
fn clip(dir: &Path, name: &str) -> PathBuf {
    let eq = dir.join(format!("{name}.png"));
    run_ok(&["synth", "-o", eq.to_str().unwrap(), "--size", "320x160", "--supersample", "1"]);
    let out = dir.join(name);
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-loop", "1", "-framerate", "30", "-i", eq.to_str().unwrap()])
        .args(["-vf", "scroll=horizontal=0.01,format=yuv420p", "-frames:v", "30", "-c:v", "libx264", "-g", "10"])
        .arg(&out)
        .status()
        .expect("ffmpeg (make test installs it)");
    assert!(st.success());
    out
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn write_config(root: &Path, camera: &str) -> PathBuf {
    let cfg = root.join("cameras.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nledger = \"{0}/ledger.jsonl\"\noutput_dir = \"{0}/out\"\ncache_dir = \"{0}/cache\"\nsettle_seconds = 0.2\npoll_seconds = 0.1\n{camera}",
            root.display()
        ),
    )
    .unwrap();
    cfg
}

/// Issue 14, case 2: a `%` in a recording's name or an output folder is text. Every frame
/// gets its own still and the ledger verifies.
#[test]
fn a_percent_sign_in_a_name_never_overwrites_a_still() {
    let root = tempdir();
    let r = root.path();
    let watch = r.join("rec");
    std::fs::create_dir_all(&watch).unwrap();
    let src = clip(r, "src.mp4");
    std::fs::copy(&src, watch.join("cam 50%.mp4")).unwrap();
    let camera = format!(
        "[[camera]]\nname = \"cam\"\nsource = {{ watch = \"{}\", pattern = \"*.mp4\" }}\n[[camera.view]]\nname = \"front\"\nsize = [64, 36]\nevery = 10\n",
        watch.display()
    );
    let cfg = write_config(r, &camera);
    run_ok(&["run", "--config", cfg.to_str().unwrap(), "--once"]);
    let stills = files(&r.join("out/cam/front"));
    assert_eq!(stills.len(), 3, "frames 0, 10 and 20 each get a file: {stills:?}");
    assert!(stills.iter().all(|n| n.starts_with("cam 50%_")), "{stills:?}");
    run_ok(&["verify", r.join("ledger.jsonl").to_str().unwrap()]);

    let out = r.join("o%ut");
    let ledger = r.join("flatten.jsonl");
    let (cfg, out_s, ledger_s) = (cfg.to_str().unwrap(), out.to_str().unwrap(), ledger.to_str().unwrap());
    run_ok(&[
        "flatten",
        src.to_str().unwrap(),
        "--config",
        cfg,
        "--camera",
        "cam",
        "--out",
        out_s,
        "--ledger",
        ledger_s,
    ]);
    assert_eq!(files(&out.join("front")).len(), 3, "{:?}", files(&out.join("front")));
    run_ok(&["verify", ledger_s]);
    // A pattern given on purpose still numbers frames; a stray '%' is refused, not guessed.
    let o = run(&["flatten", src.to_str().unwrap(), "-o", r.join("cam 50%.png").to_str().unwrap(), "--size", "64x36"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("%%"), "{}", String::from_utf8_lossy(&o.stderr));
    let pattern = r.join("shot 100%%_%03d.png");
    run_ok(&["flatten", src.to_str().unwrap(), "-o", pattern.to_str().unwrap(), "--size", "64x36", "--every", "15"]);
    assert!(r.join("shot 100%_000.png").exists() && r.join("shot 100%_015.png").exists());
}

/// Issue 14, cases 4, 9 and 14: configurations that made the daemon ingest its own outputs or
/// its ledger, delete recordings by retention, retry a file URL forever, spin on a tiny poll,
/// or that `check-config` passed while `run` refused them. Each is refused by both, naming
/// the field and value.
#[test]
fn configurations_that_lose_or_loop_are_refused_by_check_config_and_run() {
    let root = tempdir();
    let r = root.path();
    let rd = r.display();
    std::fs::create_dir_all(r.join("rec")).unwrap();
    std::fs::create_dir_all(r.join("a-folder")).unwrap();
    std::fs::write(r.join("bad.key"), "not a key").unwrap();
    let daemon =
        |extra: &str| format!("[daemon]\nledger = \"{rd}/ledger.jsonl\"\noutput_dir = \"{rd}/out\"\n{extra}\n");
    let cam = |source: &str| format!("[[camera]]\nname = \"c\"\nsource = {source}\n");
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "watch inside output_dir",
            daemon("") + &cam(&format!("{{ watch = \"{rd}/out/c/front\" }}")),
            "lies inside daemon.output_dir",
        ),
        (
            "a view's folder as watch",
            format!("[daemon]\nledger = \"{rd}/l.jsonl\"\noutput_dir = \"{rd}/rec/out\"\n")
                + &cam(&format!("{{ watch = \"{rd}/rec\" }}")),
            "would ingest its own outputs",
        ),
        (
            "ledger in the watch folder",
            format!("[daemon]\nledger = \"{rd}/rec/ledger.jsonl\"\noutput_dir = \"{rd}/out\"\n")
                + &cam(&format!("{{ watch = \"{rd}/rec\" }}")),
            "holds daemon.ledger",
        ),
        ("file URL", daemon("") + &cam("{ url = \"file:///srv/x.mp4\" }"), "source.url"),
        ("tiny poll", daemon("poll_seconds = 1e-9"), "daemon.poll_seconds"),
        ("no checkpoints", daemon("checkpoint_every = 0"), "daemon.checkpoint_every"),
        (
            "backoff upside down",
            daemon("reconnect_min_seconds = 60.0\nreconnect_max_seconds = 5.0"),
            "daemon.reconnect_min_seconds",
        ),
        ("too many threads", daemon("threads = 100000"), "daemon.threads"),
        (
            "a view named like the frames folder",
            daemon("") + &cam(&format!("{{ watch = \"{rd}/rec\" }}")) + "[[camera.view]]\nname = \"frames\"\n",
            "reserved",
        ),
        (
            "ledger is a folder",
            format!("[daemon]\nledger = \"{rd}/a-folder\"\noutput_dir = \"{rd}/out\"\n"),
            "is a folder",
        ),
        ("bad signing key", daemon(&format!("signing_key = \"{rd}/bad.key\"")), "daemon.signing_key"),
        ("no ledger", format!("[daemon]\noutput_dir = \"{rd}/out\"\n"), "daemon.ledger"),
        (
            "a bad glob",
            daemon("") + &cam(&format!("{{ watch = \"{rd}/rec\", pattern = \"*.[mp4\" }}")),
            "source.pattern",
        ),
    ];
    for (what, text, wanted) in cases {
        let cfg = r.join("c.toml");
        std::fs::write(&cfg, &text).unwrap();
        for verb in
            [&["check-config", cfg.to_str().unwrap()][..], &["run", "--config", cfg.to_str().unwrap(), "--once"]]
        {
            let o = run(verb);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{what}: {verb:?} accepted\n{text}");
            assert!(err.contains(wanted), "{what}: {verb:?}: {err}");
        }
    }
    assert!(!r.join("out").exists(), "nothing was created by a refused configuration");
    let o = run(&["--threads", "100000", "check-config", r.join("c.toml").to_str().unwrap()]);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--threads = 100000"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // check-config names every problem, not only the first.
    let cfg = r.join("c.toml");
    std::fs::write(&cfg, format!("[daemon]\nledger = \"{rd}/a-folder\"\nsigning_key = \"{rd}/bad.key\"\n")).unwrap();
    let o = run(&["check-config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    for wanted in ["is a folder", "daemon.output_dir", "daemon.signing_key"] {
        assert!(err.contains(wanted), "{wanted}: {err}");
    }
}

/// A server that answers and then drips one byte every half second: no frame ever comes.
fn drip_server() -> (u16, std::thread::JoinHandle<()>) {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let t = std::thread::spawn(move || {
        let started = std::time::Instant::now();
        listener.set_nonblocking(true).unwrap();
        while started.elapsed() < std::time::Duration::from_secs(30) {
            let Ok((mut s, _)) = listener.accept() else {
                std::thread::sleep(std::time::Duration::from_millis(50));
                continue;
            };
            s.set_nonblocking(false).unwrap();
            let mut buf = [0u8; 1024];
            let _ = s.read(&mut buf);
            let _ = s.write_all(b"HTTP/1.1 200 OK\r\nContent-Type: video/mp2t\r\n\r\n");
            while started.elapsed() < std::time::Duration::from_secs(30) {
                if s.write_all(&[0x47]).is_err() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(500));
            }
        }
    });
    (port, t)
}

/// Issue 14, case 12: a stalled stream ends within the timeout with a clear reason, never hangs.
#[test]
fn a_stream_that_drips_bytes_but_no_frames_times_out() {
    let root = tempdir();
    let (port, _server) = drip_server();
    let url = format!("http://127.0.0.1:{port}/cam.ts");
    let out = root.path().join("o_%06d.png");
    let started = std::time::Instant::now();
    let o = run(&["flatten", &url, "-o", out.to_str().unwrap(), "--size", "64x36", "--timeout", "2"]);
    let took = started.elapsed();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a stalled stream succeeded");
    assert!(err.contains("stalled"), "{err}");
    assert!(took < std::time::Duration::from_secs(15), "took {took:?} to give up on a 2 s timeout");
}

/// Issue 14, case 3: a stream's password, given as `password` or inside the URL, reaches
/// neither the ledger nor the logs.
#[test]
fn stream_credentials_never_reach_the_ledger_or_the_logs() {
    let root = tempdir();
    let r = root.path();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port(); // closed again: refused
    let cams = format!(
        "[[camera]]\nname = \"a\"\nsource = {{ url = \"rtsp://127.0.0.1:{port}/live\", username = \"admin\", password = \"Hunter2-field\", timeout_seconds = 1 }}\n[[camera.view]]\nname = \"v\"\nsize = [64, 36]\n\
         [[camera]]\nname = \"b\"\nsource = {{ url = \"http://viewer:Hunter2-inline@127.0.0.1:{port}/x.ts\", timeout_seconds = 1 }}\n[[camera.view]]\nname = \"v\"\nsize = [64, 36]\n"
    );
    let cfg = write_config(r, &cams);
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        "poll_seconds = 0.1\n",
        "poll_seconds = 0.1\nreconnect_min_seconds = 0.2\nreconnect_max_seconds = 0.4\n",
    );
    std::fs::write(&cfg, text).unwrap();
    let child = common::bin()
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let ledger = r.join("ledger.jsonl");
    let started = std::time::Instant::now();
    while std::fs::read_to_string(&ledger).map(|t| t.matches("\"kind\":\"gap\"").count()).unwrap_or(0) < 4 {
        assert!(started.elapsed() < std::time::Duration::from_secs(30), "no gaps recorded");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let out = child.wait_with_output().unwrap();
    let logs = String::from_utf8_lossy(&out.stderr);
    let text = std::fs::read_to_string(&ledger).unwrap();
    for secret in ["Hunter2-field", "Hunter2-inline"] {
        assert!(!text.contains(secret), "{secret} in the ledger");
        assert!(!logs.contains(secret), "{secret} in the logs:\n{logs}");
    }
    assert!(text.contains("admin:***@") && text.contains("viewer:***@"), "the redacted URLs are recorded");
    run_ok(&["verify", ledger.to_str().unwrap()]);
}

/// A PNG header claiming `w` × `h` pixels, with no pixels behind it.
fn png_claiming(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let idat = b"IDAT\x78\x9c\x03\x00\x00\x00\x00\x01".to_vec();
    for chunk in [ihdr, idat, b"IEND".to_vec()] {
        out.extend_from_slice(&((chunk.len() - 4) as u32).to_be_bytes());
        out.extend_from_slice(&chunk);
        out.extend_from_slice(&crc32fast::hash(&chunk).to_be_bytes());
    }
    out
}

/// Issue 14, case 14: a small file that claims a huge image is refused before memory is
/// given to it; a pipe is refused instead of blocking.
#[test]
fn huge_claims_and_pipes_are_refused_at_once() {
    let root = tempdir();
    let r = root.path();
    let huge = r.join("huge.png");
    std::fs::write(&huge, png_claiming(30_000, 30_000)).unwrap();
    let o = run(&["flatten", huge.to_str().unwrap(), "-o", r.join("o.png").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("900 megapixels"), "{err}");
    let fifo = r.join("pipe.png");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let (tx, rx) = std::sync::mpsc::channel();
    let (f, o) = (fifo.clone(), r.join("o2.png"));
    std::thread::spawn(move || {
        let _ = tx.send(run(&["flatten", f.to_str().unwrap(), "-o", o.to_str().unwrap()]));
    });
    let o = rx.recv_timeout(std::time::Duration::from_secs(20)).expect("flatten blocked on a pipe");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("not a regular file"), "{err}");
}

/// Issue 14, case 14: temporary files left by a killed writer are cleaned at start (not those
/// of a live process); a reload that would move the ledger or the outputs is refused, and
/// the refusal recorded, instead of being silently ignored.
#[test]
fn stray_temporaries_are_cleaned_and_path_changes_on_reload_are_refused() {
    let root = tempdir();
    let r = root.path();
    let watch = r.join("rec");
    std::fs::create_dir_all(&watch).unwrap();
    std::fs::create_dir_all(r.join("out/cam/front")).unwrap();
    let dead = r.join("out/cam/front/.x_000001.png.tmp.4000000");
    let alive = r.join(format!("out/cam/front/.y_000001.png.tmp.{}", std::process::id()));
    std::fs::write(&dead, b"half").unwrap();
    std::fs::write(&alive, b"half").unwrap();
    let camera = format!(
        "[[camera]]\nname = \"cam\"\nsource = {{ watch = \"{}\", pattern = \"*.mp4\" }}\n[[camera.view]]\nname = \"front\"\nsize = [64, 36]\n",
        watch.display()
    );
    let cfg = write_config(r, &camera);
    let child = common::bin()
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let ledger = r.join("ledger.jsonl");
    let wait = |what: &str, cond: &dyn Fn() -> bool| {
        let t = std::time::Instant::now();
        while !cond() {
            assert!(t.elapsed() < std::time::Duration::from_secs(20), "timed out waiting for {what}");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    };
    wait("the daemon to start", &|| r.join("out/.flat360-status.json").exists());
    assert!(!dead.exists(), "a dead writer's temporary file is removed");
    assert!(alive.exists(), "a live writer's temporary file is kept");
    let text = std::fs::read_to_string(&cfg).unwrap().replace("/out\"", "/elsewhere\"");
    std::fs::write(&cfg, text).unwrap();
    let _ = Command::new("kill").args(["-HUP", &child.id().to_string()]).status();
    wait("the refused reload", &|| std::fs::read_to_string(&ledger).is_ok_and(|t| t.contains("\"refused\"")));
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let logs = String::from_utf8_lossy(&out.stderr);
    assert!(logs.contains("daemon.output_dir") && logs.contains("restart"), "{logs}");
    assert!(!r.join("elsewhere").exists());
    run_ok(&["verify", ledger.to_str().unwrap()]);
}
