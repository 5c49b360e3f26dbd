//! Several instances sharing one folder through a real NATS JetStream server (started here on
//! a free loopback port with a temporary store): each recording flattened exactly once across
//! the cluster, duplicates by content and a junk file recorded, every ledger verifying and the
//! cluster cross-check passing; `kill -9` in the middle of a long file: another instance
//! finishes it, the killed one records its interruption when it starts again; a live stream
//! camera whose owner is killed moves to another instance within the lease, the gap recorded;
//! nats-server killed and restarted on its store in the middle of a backlog: every recording
//! processed once, the owned stream running on through it, new recordings waiting for it; as
//! root, instances in separate network namespaces (hosts) over veth, one cut off mid-file.
//! The instances' metrics endpoints are scraped for their cluster counters.

mod common;

use common::{run_ok, tempdir};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A nats-server with JetStream, killed when dropped.
struct Nats {
    child: Child,
    port: u16,
}

impl Nats {
    fn start(store: &Path) -> Nats {
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        Nats::on(store, port)
    }

    fn on(store: &Path, port: u16) -> Nats {
        Nats::at(store, "127.0.0.1", port)
    }

    fn at(store: &Path, addr: &str, port: u16) -> Nats {
        let child = Command::new("nats-server")
            .args(["-js", "-a", addr, "-p", &port.to_string(), "-sd", store.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("nats-server (scripts/install-deps.sh installs it)");
        let t = Instant::now();
        while std::net::TcpStream::connect((addr, port)).is_err() {
            assert!(t.elapsed() < Duration::from_secs(10), "nats-server did not start");
            std::thread::sleep(Duration::from_millis(50));
        }
        Nats { child, port }
    }
}

impl Drop for Nats {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn clip(dir: &Path, name: &str, frames: u32, seed: &str) -> PathBuf {
    let eq = dir.join(format!("{name}.png"));
    run_ok(&["synth", "-o", eq.to_str().unwrap(), "--size", "320x160", "--supersample", "1", "--camera-height", seed]);
    let out = dir.join(name);
    let st = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-loop", "1", "-framerate", "30", "-i", eq.to_str().unwrap()])
        .args(["-vf", "scroll=horizontal=0.01,format=yuv420p", "-frames:v", &frames.to_string()])
        .args(["-c:v", "libx264", "-g", "15"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    out
}

/// The same pictures in a container with other metadata: other bytes, cheaply.
fn variant(src: &Path, out: &Path, tag: usize) {
    let st = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-i",
            src.to_str().unwrap(),
            "-c",
            "copy",
            "-metadata",
            &format!("title=take {tag}"),
        ])
        .arg(out)
        .status()
        .unwrap();
    assert!(st.success());
}

fn config(root: &Path, instance: &str, port: u16, watch: &Path, ack_wait: f64) -> PathBuf {
    config_with(root, instance, port, watch, ack_wait, ["", "", ""])
}

/// `config` with more lines in `[daemon]`, in `[cluster]`, and more cameras after the watched
/// one.
fn config_with(root: &Path, instance: &str, port: u16, watch: &Path, ack_wait: f64, more: [&str; 3]) -> PathBuf {
    let [daemon_more, cluster_more, cameras_more] = more;
    let cfg = root.join(format!("{instance}.toml"));
    let text = format!(
        "[daemon]\noutput_dir = \"{r}/out\"\ncache_dir = \"{r}/cache\"\nsettle_seconds = 0.5\npoll_seconds = 0.2\ncheckpoint_every = 25\n{daemon_more}\
         [cluster]\nnats = \"nats://127.0.0.1:{port}\"\nname = \"test\"\ninstance = \"{instance}\"\nledger_dir = \"{r}/ledger\"\n\
         ack_wait_seconds = {ack_wait}\nmax_deliver = 3\n{cluster_more}\
         [[camera]]\nname = \"lobby\"\nsource = {{ watch = \"{w}\", pattern = \"*.mp4\" }}\n\
         [[camera.view]]\nname = \"front\"\nsize = [160, 90]\nevery = 10\n\
         [[camera.view]]\nname = \"ring\"\ntype = \"cylindrical\"\nsize = [320, 100]\noutput = \"mkv\"\n{cameras_more}",
        r = root.display(),
        w = watch.display()
    );
    std::fs::write(&cfg, text).unwrap();
    cfg
}

/// A free loopback port.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// `[daemon]` lines for a metrics endpoint on `port`.
fn metrics_at(port: u16) -> String {
    format!("metrics = \"127.0.0.1:{port}\"\n")
}

/// A scrape of the metrics endpoint on `port`.
fn scrape(port: u16) -> String {
    use std::io::Read;
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).expect("the metrics endpoint");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(b"GET /metrics HTTP/1.0\r\n\r\n").unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

/// The value of the cluster metric `name` (`flat360_cluster_NAME{instance=…}`) in a scrape.
fn metric(scraped: &str, name: &str) -> u64 {
    let prefix = format!("flat360_cluster_{name}{{instance=");
    let line = scraped.lines().find(|l| l.starts_with(&prefix)).unwrap_or_else(|| panic!("no {name} in {scraped}"));
    line.rsplit(' ').next().unwrap().parse().unwrap()
}

fn start(cfg: &Path, log: &Path) -> Child {
    common::bin()
        .args(["run", "--config", cfg.to_str().unwrap()])
        .env("FLAT360_LOG", "info")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

fn term(child: &mut Child) {
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let t = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(t.elapsed() < Duration::from_secs(15), "an instance did not stop after SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Records of `kind` in every ledger of the folder: (instance, body).
fn records(ledger_dir: &Path, kind: &str) -> Vec<(String, serde_json::Value)> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(ledger_dir) else { return out };
    for e in rd.flatten() {
        let p = e.path();
        if p.extension().is_none_or(|x| x != "jsonl") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap_or_default();
        for line in text.lines() {
            let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else { continue };
            if v["kind"] == kind {
                out.push((p.file_stem().unwrap().to_string_lossy().to_string(), v["body"].clone()));
            }
        }
    }
    out
}

fn wait_for(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(t.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn verify_cluster(ledger_dir: &Path, cfg: &Path) -> String {
    let out = common::bin()
        .args(["verify", "--cluster", ledger_dir.to_str().unwrap(), "--config", cfg.to_str().unwrap()])
        .output()
        .unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "verify --cluster failed: {text}");
    text
}

#[test]
fn three_instances_flatten_each_recording_once() {
    let root = tempdir();
    let r = root.path();
    let (watch, src, ledger_dir) = (r.join("incoming"), r.join("src"), r.join("ledger"));
    for d in [&watch, &src, &r.join("nats")] {
        std::fs::create_dir_all(d).unwrap();
    }
    let nats = Nats::start(&r.join("nats"));
    let bases = [clip(&src, "a.mp4", 20, "150"), clip(&src, "b.mp4", 20, "140"), clip(&src, "c.mp4", 20, "130")];
    // 24 recordings of distinct content, 4 duplicates by content under other names, one
    // written slowly, one junk: 30 files.
    let mut distinct = Vec::new();
    for k in 0..24 {
        let p = src.join(format!("rec{k:02}.mp4"));
        variant(&bases[k % 3], &p, k);
        distinct.push(p);
    }
    let slow = src.join("slow.mp4");
    variant(&bases[0], &slow, 99);
    let ports: Vec<u16> = (0..3).map(|_| free_port()).collect();
    let cfgs: Vec<PathBuf> = ["n1", "n2", "n3"]
        .iter()
        .zip(&ports)
        .map(|(i, p)| config_with(r, i, nats.port, &watch, 3.0, [&metrics_at(*p), "", ""]))
        .collect();
    let mut daemons: Vec<Child> =
        cfgs.iter().enumerate().map(|(i, c)| start(c, &r.join(format!("n{}.log", i + 1)))).collect();

    for (k, p) in distinct.iter().enumerate() {
        std::fs::copy(p, watch.join(p.file_name().unwrap())).unwrap();
        if k % 6 == 5 {
            std::thread::sleep(Duration::from_millis(300));
        }
    }
    for k in [1usize, 7, 12, 20] {
        std::fs::copy(&distinct[k], watch.join(format!("copy_of_{k:02}.mp4"))).unwrap();
    }
    std::fs::write(watch.join("junk.mp4"), b"this is not a recording").unwrap();
    let bytes = std::fs::read(&slow).unwrap();
    let mut f = std::fs::File::create(watch.join("slow.mp4")).unwrap();
    for chunk in bytes.chunks(bytes.len() / 4 + 1) {
        f.write_all(chunk).unwrap();
        f.flush().unwrap();
        std::thread::sleep(Duration::from_millis(250));
    }
    drop(f);

    let settled = || {
        records(&ledger_dir, "processed").len()
            + records(&ledger_dir, "duplicate").len()
            + records(&ledger_dir, "failed").len()
    };
    wait_for("30 recordings accounted for", Duration::from_secs(150), || settled() >= 30);
    // Anything still in flight would show here as a 31st record.
    std::thread::sleep(Duration::from_secs(2));
    // Each instance's metrics say what it did; summed they are the cluster's work.
    let scrapes: Vec<String> = ports.iter().map(|p| scrape(*p)).collect();
    let sum = |name: &str| scrapes.iter().map(|s| metric(s, name)).sum::<u64>();
    assert_eq!((sum("jobs_finished_total"), sum("duplicates_total"), sum("jobs_failed_total")), (25, 4, 1));
    assert!(sum("jobs_taken_total") >= 30, "{scrapes:?}");
    assert_eq!(sum("nats_connected"), 3, "{scrapes:?}");
    assert_eq!((sum("leases_owned"), sum("witness_pending")), (0, 0), "{scrapes:?}");
    for d in &mut daemons {
        term(d);
    }
    let processed = records(&ledger_dir, "processed");
    let mut shas: Vec<&str> = processed.iter().map(|(_, b)| b["sha256"].as_str().unwrap()).collect();
    shas.sort();
    shas.dedup();
    assert_eq!(
        (processed.len(), shas.len()),
        (25, 25),
        "each distinct recording processed exactly once: {processed:?}"
    );
    let dups = records(&ledger_dir, "duplicate");
    assert_eq!(dups.len(), 4, "{dups:?}");
    let failed = records(&ledger_dir, "failed");
    assert_eq!(failed.len(), 1, "{failed:?}");
    assert!(failed[0].1["path"].as_str().unwrap().ends_with("junk.mp4"));
    let workers: std::collections::BTreeSet<&str> = processed.iter().map(|(i, _)| i.as_str()).collect();
    assert!(workers.len() >= 2, "the work was shared: {workers:?}");
    // Each ledger verifies, every file and output is accounted for, checkpoints witnessed.
    let text = verify_cluster(&ledger_dir, &cfgs[0]);
    assert!(text.contains("cluster ok: 3 instance ledgers"), "{text}");
    assert!(text.contains("25 processed exactly once, 1 failed; 4 duplicates"), "{text}");
    assert!(text.contains("30 watched files accounted for"), "{text}");
    assert!(!text.contains(" 0 checkpoints match the witness stream"), "{text}");
    // A ledger cut back after its checkpoints were witnessed no longer matches the stream.
    let victim = ledger_dir.join("n1.jsonl");
    let full = std::fs::read_to_string(&victim).unwrap();
    let lines: Vec<&str> = full.lines().collect();
    let last_cp = lines.iter().rposition(|l| l.contains("\"kind\":\"checkpoint\"")).unwrap();
    let export = r.join("witness.jsonl");
    let out = common::bin()
        .args(["verify", "--cluster", ledger_dir.to_str().unwrap(), "--config", cfgs[0].to_str().unwrap()])
        .args(["--export-witness", export.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success());
    std::fs::write(&victim, lines[..last_cp - 1].iter().map(|l| format!("{l}\n")).collect::<String>()).unwrap();
    drop(nats);
    let out = common::bin()
        .args(["verify", "--cluster", ledger_dir.to_str().unwrap(), "--witness", export.to_str().unwrap()])
        .args(["--allow-open-tail"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no longer has"), "a cut-back ledger passed: {err}");
}

#[test]
fn kill_nine_in_the_middle_another_instance_finishes() {
    let root = tempdir();
    let r = root.path();
    let (watch, src, ledger_dir) = (r.join("incoming"), r.join("src"), r.join("ledger"));
    for d in [&watch, &src, &r.join("nats")] {
        std::fs::create_dir_all(d).unwrap();
    }
    let nats = Nats::start(&r.join("nats"));
    let long = clip(&src, "long.mp4", 900, "135");
    let cfg_a = config(r, "a", nats.port, &watch, 2.0);
    let b_metrics = free_port();
    let cfg_b = config_with(r, "b", nats.port, &watch, 2.0, [&metrics_at(b_metrics), "", ""]);
    let mut a = start(&cfg_a, &r.join("a.log"));
    std::fs::copy(&long, watch.join("long.mp4")).unwrap();
    // `a` takes the file and writes some of its outputs; then it is killed.
    wait_for("a started the long file", Duration::from_secs(60), || {
        records(&ledger_dir, "output").iter().any(|(i, b)| i == "a" && b["view"] == "front")
    });
    let mut b = start(&cfg_b, &r.join("b.log"));
    std::thread::sleep(Duration::from_millis(300));
    let _ = a.kill();
    let _ = a.wait();
    let killed = Instant::now();
    assert!(records(&ledger_dir, "processed").is_empty(), "killed before it finished");
    wait_for("b finished the long file", Duration::from_secs(90), || !records(&ledger_dir, "processed").is_empty());
    let failover = killed.elapsed();
    eprintln!("failover: b finished the file {:.1} s after a was killed", failover.as_secs_f64());
    let processed = records(&ledger_dir, "processed");
    assert_eq!(processed.len(), 1);
    assert_eq!(processed[0].0, "b");
    assert_eq!(processed[0].1["frames"], 900);
    // b took the file as a redelivered job and took its claim over.
    let m = scrape(b_metrics);
    assert!(metric(&m, "jobs_redelivered_total") >= 1, "{m}");
    assert_eq!(metric(&m, "takeovers_total"), 1, "{m}");
    assert_eq!(metric(&m, "jobs_finished_total"), 1, "{m}");
    // The killed instance comes back: it records that its attempt did not finish, and does
    // not take the file up again.
    let mut a = start(&cfg_a, &r.join("a2.log"));
    wait_for("a recorded its interruption", Duration::from_secs(20), || {
        records(&ledger_dir, "interrupted").iter().any(|(i, _)| i == "a")
    });
    std::thread::sleep(Duration::from_secs(2));
    term(&mut a);
    term(&mut b);
    assert_eq!(records(&ledger_dir, "processed").len(), 1, "recorded once");
    let recovery = records(&ledger_dir, "recovery");
    assert!(recovery.iter().any(|(i, _)| i == "a"), "a's restart recorded its recovery");
    // b's video of the whole file is complete: 900 frames.
    let mkv: Vec<_> =
        records(&ledger_dir, "output").into_iter().filter(|(i, o)| i == "b" && o["view"] == "ring").collect();
    assert_eq!(mkv.len(), 1, "{mkv:?}");
    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries", "stream=nb_read_frames"])
        .args(["-of", "csv=p=0", mkv[0].1["path"].as_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&probe.stdout).trim(), "900");
    let text = verify_cluster(&ledger_dir, &cfg_a);
    assert!(text.contains("1 processed exactly once"), "{text}");
    assert!(text.contains("1 attempts interrupted"), "{text}");
    drop(nats);
}

/// GStreamer's RTSP server on loopback (scripts/rtsp_server.py), killed when dropped.
struct Rtsp(Child);

impl Rtsp {
    /// Serves `clip` at `rtsp://127.0.0.1:PORT/clip` on a free port.
    fn serve(clip: &Path) -> (Rtsp, u16) {
        use std::io::BufRead;
        let port = free_port();
        let mut child = Command::new("/usr/bin/python3")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/rtsp_server.py"))
            .args([clip.to_str().unwrap(), &port.to_string()])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("python3 with GStreamer's RTSP server (scripts/install-deps.sh)");
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        assert_eq!(line.trim(), "ready");
        (Rtsp(child), port)
    }
}

impl Drop for Rtsp {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn a_stream_camera_moves_when_its_owner_is_killed() {
    let root = tempdir();
    let r = root.path();
    let (src, ledger_dir) = (r.join("src"), r.join("ledger"));
    for d in [&src, &r.join("nats")] {
        std::fs::create_dir_all(d).unwrap();
    }
    let nats = Nats::start(&r.join("nats"));
    let clip = clip(&src, "live.mp4", 300, "140");
    let (_rtsp, port) = Rtsp::serve(&clip);
    let cfg = |instance: &str| {
        let p = r.join(format!("{instance}.toml"));
        std::fs::write(
            &p,
            format!(
                "[daemon]\noutput_dir = \"{d}/out\"\nreconnect_min_seconds = 0.3\nreconnect_max_seconds = 1.0\nsegment_seconds = 2\n\
                 [cluster]\nnats = \"nats://127.0.0.1:{np}\"\nname = \"live\"\ninstance = \"{instance}\"\nledger_dir = \"{d}/ledger\"\nlease_seconds = 3\n\
                 [[camera]]\nname = \"door\"\nsource = {{ url = \"rtsp://127.0.0.1:{port}/clip\", timeout_seconds = 5 }}\n\
                 [[camera.view]]\nname = \"front\"\nsize = [160, 90]\nevery = 15\n",
                d = r.display(),
                np = nats.port
            ),
        )
        .unwrap();
        p
    };
    let (cfg_a, cfg_b) = (cfg("a"), cfg("b"));
    let mut a = start(&cfg_a, &r.join("a.log"));
    wait_for("a owns the camera", Duration::from_secs(30), || {
        records(&ledger_dir, "output").iter().any(|(i, _)| i == "a")
    });
    let mut b = start(&cfg_b, &r.join("b.log"));
    std::thread::sleep(Duration::from_secs(3));
    assert!(records(&ledger_dir, "connect").iter().all(|(i, _)| i == "a"), "one owner at a time");
    let _ = a.kill();
    let _ = a.wait();
    let killed = Instant::now();
    wait_for("b took the camera over", Duration::from_secs(10), || {
        records(&ledger_dir, "connect").iter().any(|(i, _)| i == "b")
    });
    let failover = killed.elapsed();
    eprintln!("stream failover: b connected {:.1} s after a was killed", failover.as_secs_f64());
    assert!(failover <= Duration::from_secs(10));
    let gaps = records(&ledger_dir, "gap");
    assert!(gaps.iter().any(|(i, g)| i == "b" && g["reason"].as_str().unwrap().contains("taken over")), "{gaps:?}");
    term(&mut b);
}

#[test]
fn nats_server_restart_during_work_loses_nothing() {
    let root = tempdir();
    let r = root.path();
    let (watch, src, ledger_dir, store) = (r.join("incoming"), r.join("src"), r.join("ledger"), r.join("nats"));
    for d in [&watch, &src, &store] {
        std::fs::create_dir_all(d).unwrap();
    }
    let nats = Nats::start(&store);
    let port = nats.port;
    // A live camera whose stream outlasts the test (80 s), and a backlog of 12 recordings.
    let live = clip(&src, "live.mp4", 2400, "140");
    let (_rtsp, rtsp_port) = Rtsp::serve(&live);
    let bases = [clip(&src, "a.mp4", 240, "150"), clip(&src, "b.mp4", 240, "130")];
    let recs: Vec<PathBuf> = (0..16)
        .map(|k| {
            let p = src.join(format!("rec{k:02}.mp4"));
            variant(&bases[k % 2], &p, k);
            p
        })
        .collect();
    let door = format!(
        "[[camera]]\nname = \"door\"\nsource = {{ url = \"rtsp://127.0.0.1:{rtsp_port}/clip\", timeout_seconds = 5 }}\n\
         [[camera.view]]\nname = \"live\"\nsize = [160, 90]\nevery = 15\n"
    );
    let ports = [free_port(), free_port()];
    let cfgs: Vec<PathBuf> = ["a", "b"]
        .iter()
        .zip(ports)
        .map(|(i, p)| config_with(r, i, port, &watch, 3.0, [&metrics_at(p), "lease_seconds = 3\n", &door]))
        .collect();
    let scrape_of = |who: &str| scrape(ports[usize::from(who == "b")]);
    let mut daemons: Vec<Child> =
        cfgs.iter().zip(["a", "b"]).map(|(c, i)| start(c, &r.join(format!("{i}.log")))).collect();
    for p in &recs[..12] {
        std::fs::copy(p, watch.join(p.file_name().unwrap())).unwrap();
    }
    let live_outputs =
        |who: &str| records(&ledger_dir, "output").iter().filter(|(i, o)| i == who && o["view"] == "live").count();
    let owner = || records(&ledger_dir, "connect").first().map(|(i, _)| i.clone());
    wait_for("the live camera owned and two recordings processed", Duration::from_secs(60), || {
        owner().is_some_and(|o| live_outputs(&o) > 0) && records(&ledger_dir, "processed").len() >= 2
    });
    let owner = owner().unwrap();
    let before = records(&ledger_dir, "processed").len();
    assert!(before < 12, "the server must die in the middle of the backlog ({before} of 12 already done)");

    // The server dies (kill -9) in the middle of the backlog.
    drop(nats);
    let down = Instant::now();
    let streamed_at_kill = live_outputs(&owner);
    // New recordings dropped while it is down: they wait.
    for p in &recs[12..] {
        std::fs::copy(p, watch.join(p.file_name().unwrap())).unwrap();
    }
    std::thread::sleep(Duration::from_secs(3));
    for who in ["a", "b"] {
        assert_eq!(metric(&scrape_of(who), "nats_connected"), 0, "{who} knows NATS is down");
    }
    std::thread::sleep(Duration::from_secs(3));
    let streamed_while_down = live_outputs(&owner) - streamed_at_kill;
    assert!(streamed_while_down >= 4, "the owned live stream kept running without NATS: {streamed_while_down} stills");
    let nats = Nats::on(&store, port);
    let back = Instant::now();
    eprintln!("nats-server was down {:.1} s", back.duration_since(down).as_secs_f64());

    wait_for("16 recordings processed after the restart", Duration::from_secs(90), || {
        records(&ledger_dir, "processed").len() >= 16
    });
    eprintln!("after the restart: all 16 recordings processed in {:.1} s", back.elapsed().as_secs_f64());
    // Anything processed twice would show here as a 17th record.
    std::thread::sleep(Duration::from_secs(4));
    let streamed_after = live_outputs(&owner);
    let other = if owner == "a" { "b" } else { "a" };
    let (mo, mx) = (scrape_of(&owner), scrape_of(other));
    assert_eq!((metric(&mo, "leases_owned"), metric(&mx, "leases_owned")), (1, 0), "{mo}{mx}");
    for m in [&mo, &mx] {
        assert_eq!((metric(m, "nats_connected"), metric(m, "witness_pending")), (1, 0), "{m}");
    }
    assert_eq!(metric(&mo, "jobs_finished_total") + metric(&mx, "jobs_finished_total"), 16, "{mo}{mx}");
    for d in &mut daemons {
        term(d);
    }
    let processed = records(&ledger_dir, "processed");
    let mut paths: Vec<&str> = processed.iter().map(|(_, b)| b["path"].as_str().unwrap()).collect();
    paths.sort();
    paths.dedup();
    assert_eq!((processed.len(), paths.len()), (16, 16), "each recording processed exactly once: {processed:?}");
    assert!(records(&ledger_dir, "failed").is_empty(), "{:?}", records(&ledger_dir, "failed"));
    // The stream camera stayed with its owner through the outage and the restart: one session.
    let connects = records(&ledger_dir, "connect");
    assert!(connects.iter().all(|(i, _)| *i == owner), "the camera stayed with {owner}: {connects:?}");
    assert_eq!(connects.len(), 1, "one session, never cut: {connects:?}");
    assert!(records(&ledger_dir, "gap").is_empty(), "{:?}", records(&ledger_dir, "gap"));
    assert!(streamed_after > streamed_at_kill + streamed_while_down, "it streamed on after the restart");
    let text = verify_cluster(&ledger_dir, &cfgs[0]);
    assert!(text.contains("16 processed exactly once"), "{text}");
    assert!(text.contains("16 watched files accounted for"), "{text}");
    drop(nats);
}

/// Hosts on one machine: network namespaces, each with a veth pair whose other end is on a
/// bridge in this namespace, where nats-server listens on the bridge's address. Removed when
/// dropped.
struct Hosts {
    bridge: String,
    subnet: String,
    hosts: Vec<(String, String)>,
}

impl Hosts {
    /// `n` namespaces, or why not (not root: `ip netns` needs it).
    fn new(n: usize) -> Result<Hosts, String> {
        let uid = std::fs::read_to_string("/proc/self/status").ok().and_then(|s| {
            s.lines().find(|l| l.starts_with("Uid:")).map(|l| l.split_whitespace().nth(1).unwrap_or("").to_string())
        });
        if uid.as_deref() != Some("0") {
            return Err("not root: separate network namespaces need it".into());
        }
        let tag = std::process::id() % 100_000;
        let subnet = format!("10.213.{}", 20 + tag % 200);
        let mut hosts = Hosts { bridge: format!("f3b{tag}"), subnet: subnet.clone(), hosts: Vec::new() };
        let ip = |args: &[&str]| {
            let st = Command::new("ip").args(args).status().expect("ip (iproute2: scripts/install-deps.sh)");
            assert!(st.success(), "ip {args:?} failed");
        };
        let br = hosts.bridge.clone();
        ip(&["link", "add", &br, "type", "bridge"]);
        ip(&["addr", "add", &format!("{subnet}.1/24"), "dev", &br]);
        ip(&["link", "set", &br, "up"]);
        for k in 0..n {
            let (ns, host_end, peer) = (format!("f3n{tag}_{k}"), format!("f3v{tag}_{k}"), format!("f3p{tag}_{k}"));
            ip(&["netns", "add", &ns]);
            hosts.hosts.push((ns.clone(), host_end.clone()));
            ip(&["link", "add", &host_end, "type", "veth", "peer", "name", &peer]);
            ip(&["link", "set", &peer, "netns", &ns]);
            ip(&["link", "set", &host_end, "master", &br, "up"]);
            ip(&["-n", &ns, "addr", "add", &format!("{subnet}.{}/24", k + 2), "dev", &peer]);
            ip(&["-n", &ns, "link", "set", &peer, "up"]);
            ip(&["-n", &ns, "link", "set", "lo", "up"]);
        }
        Ok(hosts)
    }

    /// The address nats-server listens on (the bridge's).
    fn server(&self) -> String {
        format!("{}.1", self.subnet)
    }

    /// Host `k`'s link to the others up or down (a partition).
    fn link(&self, k: usize, up: bool) {
        let st = Command::new("ip")
            .args(["link", "set", &self.hosts[k].1, if up { "up" } else { "down" }])
            .status()
            .unwrap();
        assert!(st.success());
    }

    /// `flat360 run` on host `k`.
    fn start(&self, k: usize, cfg: &Path, log: &Path) -> Child {
        Command::new("ip")
            .args(["netns", "exec", &self.hosts[k].0, env!("CARGO_BIN_EXE_flat360"), "run", "--config"])
            .arg(cfg)
            .env("FLAT360_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .unwrap()
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for (ns, host_end) in &self.hosts {
            let _ = Command::new("ip").args(["link", "del", host_end]).status();
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
        let _ = Command::new("ip").args(["link", "del", &self.bridge]).status();
    }
}

#[test]
fn instances_on_separate_hosts_and_one_cut_off_mid_file() {
    let hosts = match Hosts::new(2) {
        Ok(h) => h,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let root = tempdir();
    let r = root.path();
    let (watch, src, ledger_dir) = (r.join("incoming"), r.join("src"), r.join("ledger"));
    for d in [&watch, &src, &r.join("nats")] {
        std::fs::create_dir_all(d).unwrap();
    }
    let port = free_port();
    let nats = Nats::at(&r.join("nats"), &hosts.server(), port);
    let server = hosts.server();
    let cfg = |instance: &str| {
        let c = config(r, instance, port, &watch, 2.0);
        let text = std::fs::read_to_string(&c).unwrap().replace("nats://127.0.0.1:", &format!("nats://{server}:"));
        std::fs::write(&c, text).unwrap();
        c
    };
    let (cfg_a, cfg_b) = (cfg("a"), cfg("b"));
    let base = clip(&src, "base.mp4", 120, "150");
    let long = clip(&src, "long.mp4", 900, "135");
    let mut a = hosts.start(0, &cfg_a, &r.join("a.log"));
    let mut b = hosts.start(1, &cfg_b, &r.join("b.log"));
    // Ten recordings shared by the two hosts over the bridge.
    for k in 0..10 {
        variant(&base, &watch.join(format!("rec{k:02}.mp4")), k);
    }
    wait_for("10 recordings processed", Duration::from_secs(90), || records(&ledger_dir, "processed").len() >= 10);
    let processed = records(&ledger_dir, "processed");
    let workers: std::collections::BTreeSet<&str> = processed.iter().map(|(i, _)| i.as_str()).collect();
    assert_eq!(workers.len(), 2, "both hosts worked: {processed:?}");

    // Host a is cut off in the middle of a long file, longer than ack_wait: b takes it over.
    // When a's link comes back, a finds its claim taken and records its attempt interrupted.
    let outputs_of_a =
        || records(&ledger_dir, "output").iter().filter(|(i, o)| i == "a" && o["view"] == "front").count();
    let before = outputs_of_a();
    term(&mut b);
    std::fs::copy(&long, watch.join("long.mp4")).unwrap();
    wait_for("a started the long file", Duration::from_secs(60), || outputs_of_a() > before);
    let mut b = hosts.start(1, &cfg_b, &r.join("b2.log"));
    hosts.link(0, false);
    let cut = Instant::now();
    let long_done =
        || records(&ledger_dir, "processed").iter().any(|(_, p)| p["path"].as_str().unwrap().ends_with("long.mp4"));
    wait_for("b finished the long file", Duration::from_secs(60), long_done);
    eprintln!("partition: b finished the long file {:.1} s after a was cut off", cut.elapsed().as_secs_f64());
    hosts.link(0, true);
    wait_for("a recorded that it lost the file", Duration::from_secs(60), || {
        records(&ledger_dir, "interrupted").iter().any(|(i, _)| i == "a")
    });
    std::thread::sleep(Duration::from_secs(2));
    term(&mut a);
    term(&mut b);
    let long: Vec<_> = records(&ledger_dir, "processed")
        .into_iter()
        .filter(|(_, p)| p["path"].as_str().unwrap().ends_with("long.mp4"))
        .collect();
    assert_eq!(long.len(), 1, "the long file processed once: {long:?}");
    assert_eq!(long[0].0, "b");
    let lost = records(&ledger_dir, "interrupted");
    assert!(
        lost.iter().any(|(i, x)| i == "a" && x["reason"].as_str().unwrap().contains("took the recording over")),
        "{lost:?}"
    );
    let text = verify_cluster(&ledger_dir, &cfg_a);
    assert!(text.contains("11 processed exactly once"), "{text}");
    drop(nats);
}
