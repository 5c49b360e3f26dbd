//! The daemon end to end: files dropped into a watched folder (one written slowly in pieces,
//! a junk file, a duplicate), a configuration reload, SIGTERM in the middle, a restart that
//! reprocesses nothing, a live stream that drops and comes back; afterwards the ledger
//! verifies and every expected view exists.

mod common;

use common::{run_ok, tempdir};
use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn clip(dir: &Path, name: &str, frames: u32, seed: &str) -> std::path::PathBuf {
    let eq = dir.join(format!("{name}.png"));
    run_ok(&["synth", "-o", eq.to_str().unwrap(), "--size", "320x160", "--supersample", "1", "--camera-height", seed]);
    let out = dir.join(name);
    let st = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-loop",
            "1",
            "-framerate",
            "30",
            "-i",
            eq.to_str().unwrap(),
            "-vf",
            "scroll=horizontal=0.01,format=yuv420p",
        ])
        .args(["-frames:v", &frames.to_string(), "-c:v", "libx264", "-g", "15"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    out
}

fn kinds(ledger: &Path, kind: &str) -> usize {
    std::fs::read_to_string(ledger).map(|t| t.matches(&format!("\"kind\":\"{kind}\"")).count()).unwrap_or(0)
}

fn wait_for(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(t.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn config(root: &Path, cameras: &str) -> std::path::PathBuf {
    let cfg = root.join("cameras.toml");
    let text = format!(
        "[daemon]\nledger = \"{0}/ledger.jsonl\"\noutput_dir = \"{0}/out\"\ncache_dir = \"{0}/cache\"\nsettle_seconds = 0.6\npoll_seconds = 0.2\nreconnect_min_seconds = 0.3\nreconnect_max_seconds = 1.0\n{cameras}",
        root.display()
    );
    // Write atomically so the daemon never reads half a file.
    let tmp = root.join(".cameras.toml.tmp");
    std::fs::write(&tmp, text).unwrap();
    std::fs::rename(&tmp, &cfg).unwrap();
    cfg
}

fn camera(name: &str, dir: &Path) -> String {
    format!(
        "[[camera]]\nname = \"{name}\"\nsource = {{ watch = \"{}\", pattern = \"*.mp4\" }}\n[[camera.view]]\nname = \"front\"\nsize = [160, 90]\nevery = 10\n[[camera.view]]\nname = \"ring\"\ntype = \"cylindrical\"\nsize = [320, 100]\noutput = \"mkv\"\n",
        dir.display()
    )
}

fn start(cfg: &Path) -> Child {
    common::bin()
        .args(["run", "--config", cfg.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn term(child: &mut Child) -> std::process::ExitStatus {
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let t = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            assert!(t.elapsed() < Duration::from_secs(8), "took {:?} to stop", t.elapsed());
            return st;
        }
        assert!(t.elapsed() < Duration::from_secs(10), "did not stop after SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn watched_folders_reload_sigterm_and_restart() {
    let root = tempdir();
    let r = root.path();
    let (lobby, annex, src) = (r.join("lobby"), r.join("annex"), r.join("src"));
    for d in [&lobby, &annex, &src] {
        std::fs::create_dir_all(d).unwrap();
    }
    // The clips needed later are made while the daemon works on the first ones.
    let later = {
        let src = src.clone();
        std::thread::spawn(move || {
            [clip(&src, "b.mp4", 30, "145"), clip(&src, "c.mp4", 30, "135"), clip(&src, "long.mp4", 600, "130")]
        })
    };
    let a = clip(&src, "a.mp4", 40, "150");
    let slow = clip(&src, "slow.mp4", 40, "140");
    let ledger = r.join("ledger.jsonl");
    let cfg = config(r, &camera("lobby", &lobby));
    let mut daemon = start(&cfg);

    std::fs::copy(&a, lobby.join("a.mp4")).unwrap();
    std::fs::write(lobby.join("junk.mp4"), b"this is not a recording").unwrap();
    // A recorder writing slowly: several pieces with pauses shorter than the settling time.
    let bytes = std::fs::read(&slow).unwrap();
    let mut f = std::fs::File::create(lobby.join("slow.mp4")).unwrap();
    for chunk in bytes.chunks(bytes.len() / 5 + 1) {
        f.write_all(chunk).unwrap();
        f.flush().unwrap();
        std::thread::sleep(Duration::from_millis(250));
    }
    drop(f);
    wait_for("two files processed and one set aside", Duration::from_secs(60), || {
        kinds(&ledger, "processed") == 2 && kinds(&ledger, "failed") == 1
    });
    // A duplicate of an earlier recording under another name.
    std::fs::copy(&a, lobby.join("a-copy.mp4")).unwrap();
    wait_for("the duplicate", Duration::from_secs(30), || kinds(&ledger, "duplicate") == 1);

    // Reload: a second camera appears; the first keeps running.
    config(r, &format!("{}{}", camera("lobby", &lobby), camera("annex", &annex)));
    wait_for("the reload", Duration::from_secs(10), || kinds(&ledger, "reload") == 1);
    let [b, c, long] = later.join().unwrap();
    std::fs::copy(&b, annex.join("b.mp4")).unwrap();
    std::fs::copy(&c, lobby.join("c.mp4")).unwrap();
    wait_for("files of both cameras", Duration::from_secs(60), || kinds(&ledger, "processed") == 4);

    // SIGTERM in the middle of a long recording.
    std::fs::copy(&long, annex.join("long.mp4")).unwrap();
    wait_for("the long file to start", Duration::from_secs(30), || kinds(&ledger, "input") >= 6);
    assert_eq!(kinds(&ledger, "duplicate"), 1);
    std::thread::sleep(Duration::from_millis(300));
    let st = term(&mut daemon);
    assert!(st.success(), "exit status {st}");
    assert!(std::fs::read_to_string(&ledger).unwrap().trim_end().ends_with("}"));
    run_ok(&["verify", ledger.to_str().unwrap()]);

    // A restart processes the interrupted file and nothing else again.
    let processed_before = kinds(&ledger, "processed");
    run_ok(&["run", "--config", cfg.to_str().unwrap(), "--once"]);
    assert_eq!(kinds(&ledger, "processed"), processed_before + 1, "only the interrupted file is taken up again");
    run_ok(&["run", "--config", cfg.to_str().unwrap(), "--once"]);
    assert_eq!(kinds(&ledger, "processed"), processed_before + 1, "a restart reprocesses nothing");
    run_ok(&["verify", ledger.to_str().unwrap()]);

    // Every expected view exists: frames 0, 10, 20, 30 of each recording, and one video each.
    for (cam, stem) in [("lobby", "a"), ("lobby", "slow"), ("lobby", "c"), ("annex", "b"), ("annex", "long")] {
        let front: Vec<_> = std::fs::read_dir(r.join("out").join(cam).join("front"))
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().to_string()))
            .filter(|n| n.starts_with(&format!("{stem}_")) && n.ends_with(".png"))
            .collect();
        assert!(front.len() >= 3, "{cam}/{stem}: {front:?}");
        let ring = std::fs::read_dir(r.join("out").join(cam).join("ring")).unwrap().count();
        assert!(ring >= 1);
    }
    // The originals are untouched.
    assert_eq!(std::fs::read(lobby.join("a.mp4")).unwrap(), std::fs::read(&a).unwrap());
}

#[test]
fn a_live_stream_that_drops_and_comes_back_is_reconnected_and_recorded() {
    let root = tempdir();
    let r = root.path();
    let src = clip(r, "cam.mp4", 60, "150");
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let url = format!("http://127.0.0.1:{port}/cam.ts");
    let serve = || {
        Command::new("ffmpeg")
            .args([
                "-v",
                "error",
                "-re",
                "-i",
                src.to_str().unwrap(),
                "-c",
                "copy",
                "-f",
                "mpegts",
                "-listen",
                "1",
                &url,
            ])
            .stdin(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut server = serve();
    std::thread::sleep(Duration::from_millis(500));
    let mport = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let cfg = config(r, &format!("[[camera]]\nname = \"live\"\nsource = {{ url = \"{url}\", timeout_seconds = 3 }}\n[[camera.view]]\nname = \"front\"\nsize = [160, 90]\nevery = 15\n"));
    let text = std::fs::read_to_string(&cfg).unwrap().replacen(
        "[daemon]\n",
        &format!("[daemon]\nmetrics = \"127.0.0.1:{mport}\"\n"),
        1,
    );
    std::fs::write(&cfg, text).unwrap();
    let ledger = r.join("ledger.jsonl");
    let mut daemon = start(&cfg);
    // The server serves one client and exits: the camera "drops". Bring it back.
    let _ = server.wait();
    wait_for("the gap", Duration::from_secs(20), || kinds(&ledger, "gap") >= 1);
    let mut server = serve();
    wait_for("the reconnection", Duration::from_secs(20), || {
        kinds(&ledger, "connect") >= 2 && kinds(&ledger, "output") >= 5
    });
    let _ = server.wait();
    // Metrics on the loopback endpoint (rendered at each request), and the same in `flat360 status`.
    let mut sock = std::net::TcpStream::connect(("127.0.0.1", mport)).unwrap();
    sock.write_all(b"GET /metrics HTTP/1.0\r\n\r\n").unwrap();
    let mut body = String::new();
    std::io::Read::read_to_string(&mut sock, &mut body).unwrap();
    assert!(
        body.contains("flat360_frames_out_total{camera=\"live\"}") && body.contains("flat360_errors_total"),
        "{body}"
    );
    assert!(body.contains("flat360_lut_cache_total{origin=\"built\"}"), "{body}");
    let status = run_ok(&["status", "--config", cfg.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&status.stdout).contains("live"));
    let st = term(&mut daemon);
    assert!(st.success());
    run_ok(&["verify", ledger.to_str().unwrap()]);
    let shots = std::fs::read_dir(r.join("out/live/front")).unwrap().count();
    assert!(shots >= 5, "{shots} views from the two sessions");
}

#[test]
fn check_config_reports_every_problem_with_its_line() {
    let root = tempdir();
    let cfg = root.path().join("bad.toml");
    std::fs::write(
        &cfg,
        "[daemon]\nmetrics = \"0.0.0.0:9360\"\n\n[[camera]]\nname = \"a\"\nprojection = \"fisheye\"\nfov = -1\n\n[[camera]]\nname = \"b\"\n[[camera.view]]\nname = \"v\"\nhfov = 200.0\n",
    )
    .unwrap();
    let out = common::run(&["check-config", cfg.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("daemon.metrics") && err.contains("loopback"), "{err}");
    assert!(err.contains("line 7") && err.contains("fov = -1"), "{err}");
    assert!(err.contains("line 13") && err.contains("hfov = 200"), "{err}");
    for example in ["ceiling-fisheye.toml", "theta-equirect.toml", "theta-dual-fisheye.toml", "demo.toml"] {
        run_ok(&["check-config", &format!("{}/config/{example}", env!("CARGO_MANIFEST_DIR"))]);
    }
}

#[test]
fn outputs_past_retention_are_deleted_and_recorded() {
    let root = tempdir();
    let r = root.path();
    let lobby = r.join("lobby");
    std::fs::create_dir_all(&lobby).unwrap();
    let a = clip(r, "a.mp4", 20, "150");
    std::fs::copy(&a, lobby.join("a.mp4")).unwrap();
    let cfg = config(r, &camera("lobby", &lobby));
    run_ok(&["run", "--config", cfg.to_str().unwrap(), "--once"]);
    let ledger = r.join("ledger.jsonl");
    assert_eq!(kinds(&ledger, "processed"), 1);
    // Age every output by ten days, then run with a retention of one day.
    let st = Command::new("sh")
        .arg("-c")
        .arg(format!("find '{}' -type f -exec touch -d '10 days ago' {{}} +", r.join("out/lobby").display()))
        .status()
        .unwrap();
    assert!(st.success());
    let text = std::fs::read_to_string(&cfg).unwrap().replacen("[daemon]\n", "[daemon]\nretention_days = 1.0\n", 1);
    std::fs::write(&cfg, text).unwrap();
    run_ok(&["run", "--config", cfg.to_str().unwrap(), "--once"]);
    assert_eq!(kinds(&ledger, "retired"), 1);
    let left: usize =
        ["front", "ring"].iter().map(|v| std::fs::read_dir(r.join("out/lobby").join(v)).unwrap().count()).sum();
    assert_eq!(left, 0, "outputs past retention remain");
    // The deletions are recorded, so the ledger still verifies.
    run_ok(&["verify", ledger.to_str().unwrap()]);
}

/// The metrics endpoint's text, by (metric, camera, le).
fn scrape(port: u16) -> std::collections::HashMap<(String, String, String), f64> {
    let mut sock = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    sock.write_all(b"GET /metrics HTTP/1.0\r\n\r\n").unwrap();
    let mut body = String::new();
    std::io::Read::read_to_string(&mut sock, &mut body).unwrap();
    let mut out = std::collections::HashMap::new();
    for line in body.lines().filter(|l| l.starts_with("flat360_") && l.contains("camera=")) {
        let Some((name, rest)) = line.split_once('{') else { continue };
        let Some((labels, value)) = rest.rsplit_once("} ") else { continue };
        let label = |k: &str| {
            labels.split(',').find_map(|p| p.strip_prefix(&format!("{k}=\""))).map(|v| v.trim_end_matches('"'))
        };
        let key = (name.to_string(), label("camera").unwrap_or("").to_string(), label("le").unwrap_or("").to_string());
        out.insert(key, value.parse().unwrap());
    }
    out
}

#[test]
fn a_stream_remapped_slower_than_it_comes_drops_counted_frames_and_shows_its_lag() {
    let root = tempdir();
    let r = root.path();
    let src = clip(r, "cam.mp4", 150, "150");
    // GStreamer's RTSP server, each client a session from the clip's start (as `make capacity`).
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut server = Command::new("/usr/bin/python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/rtsp_server.py"))
        .args([src.to_str().unwrap(), &port.to_string(), "--sessions"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("the RTSP test server (make test installs GStreamer)");
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(server.stdout.take().unwrap()), &mut line).unwrap();
    assert_eq!(line.trim(), "ready");
    // Two big lanczos3 views of a 30 fps stream: far more work per frame than 33 ms on any
    // machine this runs on, so the decode thread must drop frames.
    let mport = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut cams = format!(
        "[[camera]]\nname = \"heavy\"\nsource = {{ url = \"rtsp://127.0.0.1:{port}/clip\", timeout_seconds = 5 }}\n"
    );
    for (name, az) in [("a", 0.0), ("b", 180.0)] {
        cams += &format!(
            "[[camera.view]]\nname = \"{name}\"\nazimuth = {az}\nsize = [3840, 1920]\ninterp = \"lanczos3\"\n"
        );
    }
    let cfg = config(r, &cams);
    let text = std::fs::read_to_string(&cfg).unwrap().replacen(
        "[daemon]\n",
        &format!("[daemon]\nmetrics = \"127.0.0.1:{mport}\"\n"),
        1,
    );
    std::fs::write(&cfg, text).unwrap();
    let mut daemon = common::bin()
        .args(["run", "--config", cfg.to_str().unwrap(), "--discard"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let get = |m: &std::collections::HashMap<(String, String, String), f64>, k: &str, le: &str| {
        m.get(&(k.to_string(), "heavy".to_string(), le.to_string())).copied()
    };
    let mut m = Default::default();
    wait_for("frames measured and dropped", Duration::from_secs(60), || {
        m = std::net::TcpStream::connect(("127.0.0.1", mport)).map(|_| scrape(mport)).unwrap_or_default();
        get(&m, "flat360_dropped_total", "").unwrap_or(0.0) >= 5.0
            && get(&m, "flat360_lag_seconds_count", "").unwrap_or(0.0) >= 5.0
    });
    let (frames_in, dropped) =
        (get(&m, "flat360_frames_in_total", "").unwrap(), get(&m, "flat360_dropped_total", "").unwrap());
    let count = get(&m, "flat360_lag_seconds_count", "").unwrap();
    // Every decoded frame is either measured or dropped (up to 8 queued, one in the remap).
    assert!((frames_in - count - dropped).abs() <= 12.0, "in {frames_in}, measured {count}, dropped {dropped}");
    let mut buckets: Vec<(f64, f64)> = m
        .iter()
        .filter(|((k, c, _), _)| k == "flat360_lag_seconds_bucket" && c == "heavy")
        .map(|((_, _, le), v)| (if le == "+Inf" { f64::INFINITY } else { le.parse().unwrap() }, *v))
        .collect();
    buckets.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(buckets.len() >= 10 && buckets.iter().any(|b| b.0 == 1.0), "{buckets:?}");
    assert!(buckets.windows(2).all(|w| w[0].1 <= w[1].1), "cumulative: {buckets:?}");
    assert_eq!(buckets.last().unwrap().1, count);
    // The p99 over the last minute (all the frames so far) lies in the histogram's 99 % bucket.
    let p99 = get(&m, "flat360_lag_p99_ms", "").unwrap() / 1000.0;
    assert!(p99 > 0.0, "each frame takes time to render");
    let cum = |bound: f64| buckets.iter().rev().find(|b| b.0 <= bound).map_or(0.0, |b| b.1);
    let above = buckets.iter().find(|b| b.0 >= p99).unwrap();
    assert!(above.1 >= 0.99 * count - 3.0, "p99 {p99} s: {buckets:?}");
    assert!(cum(p99 - 1e-9) <= 0.99 * count + 3.0, "p99 {p99} s: {buckets:?}");
    assert!(get(&m, "flat360_lag_ms", "").is_some());
    let status = run_ok(&["status", "--config", cfg.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&status.stdout).contains("p99 ms"));
    assert!(term(&mut daemon).success());
    let _ = server.kill();
    let _ = server.wait();
    // --discard: no view was written, and yet every frame is committed (the frames' sidecar).
    for v in ["a", "b"] {
        let written = std::fs::read_dir(r.join("out/heavy").join(v)).map(|d| d.count()).unwrap_or(0);
        assert_eq!(written, 0, "view {v}");
    }
    let ledger = r.join("ledger.jsonl");
    assert!(kinds(&ledger, "output") >= 1);
    assert!(std::fs::read_dir(r.join("out/heavy/frames")).unwrap().count() >= 1);
    run_ok(&["verify", ledger.to_str().unwrap()]);
    // A watched folder is never "processed" without its outputs.
    let lobby = r.join("lobby");
    std::fs::create_dir_all(&lobby).unwrap();
    let cfg = config(r, &camera("lobby", &lobby));
    let out = common::run(&["run", "--config", cfg.to_str().unwrap(), "--discard"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--discard"), "{}", String::from_utf8_lossy(&out.stderr));
}
