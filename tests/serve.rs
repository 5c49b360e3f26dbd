//! `flat360 serve` through its HTTP API, the real binary on a free port (SPEC §9): the first
//! line, the token, Host/Origin refusals, a request head that never ends, paths outside the
//! watch and case folders (never opened: a FIFO there would hang an open), every endpoint, byte
//! equality with `extract` and `measure --json`, export then `verify --reproduce` on the case
//! ledger; and one route for video frames (SPEC §5): the daemon, `flatten VIDEO`, `extract` and
//! `serve` give the same bytes for the same frame and view.

mod common;

use common::serve_kit::{fixture, Server};
use common::{run, run_ok};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn error_of(b: &[u8]) -> String {
    let v: Value =
        serde_json::from_slice(b).unwrap_or_else(|_| panic!("JSON error body: {}", String::from_utf8_lossy(b)));
    v["error"].as_str().expect("{\"error\": …}").to_string()
}

fn recording_id(s: &Server) -> String {
    let list = s.json("/api/recordings?camera=room");
    list[0]["id"].as_str().unwrap().to_string()
}

#[test]
fn the_first_line_the_token_and_foreign_pages() {
    let f = fixture();
    let s = Server::start(&f.config, &f.dir.path().join("case"), None);
    assert!(s.token.len() >= 32 && s.token.bytes().all(|b| b.is_ascii_hexdigit()), "{}", s.first_line);
    let other = Server::start(&f.config, &f.dir.path().join("case2"), None);
    assert_ne!(s.token, other.token, "a fresh token each start");
    assert_ne!(s.port, other.port, "port 0 picks a free port");
    drop(other);

    // The page needs no token; nothing else is served without it.
    let (st, _, page) = s.request("GET", "/", &[("Authorization", "")], b"");
    assert_eq!(st, 200);
    assert!(String::from_utf8_lossy(&page).contains("flat360"));
    let (st, _, b) = s.request("GET", "/api/cameras", &[("Authorization", "")], b"");
    assert_eq!(st, 401, "{}", String::from_utf8_lossy(&b));
    assert!(error_of(&b).contains("token"));
    let (st, _, _) = s.request("GET", "/api/cameras", &[("Authorization", "Bearer 0123")], b"");
    assert_eq!(st, 401);
    let wrong = format!("Bearer {}0", s.token);
    assert_eq!(s.request("GET", "/api/cameras", &[("Authorization", &wrong)], b"").0, 401);
    let q = format!("/api/cameras?token={}", s.token);
    assert_eq!(s.request("GET", &q, &[("Authorization", "")], b"").0, 200, "token= in the query");
    assert_eq!(s.request("GET", "/api/recordings?camera=room", &[("Authorization", "")], b"").0, 401);
    assert_eq!(s.request("POST", "/api/export", &[("Authorization", "")], b"{}").0, 401);
    assert_eq!(s.request("GET", "/api/frame", &[("Authorization", "")], b"").0, 401);

    // Another site's page, and DNS rebinding (its name, our address): 403, even with the token.
    let (st, _, b) = s.request("GET", "/api/cameras", &[("Origin", "http://evil.example")], b"");
    assert_eq!(st, 403);
    assert!(error_of(&b).contains("Origin"));
    let port = s.port.to_string();
    let other_port = format!("http://127.0.0.1:{}", s.port + 1);
    assert_eq!(s.request("GET", "/api/cameras", &[("Origin", &other_port)], b"").0, 403);
    let rebound = format!("evil.example:{port}");
    let (st, _, b) = s.request("GET", "/api/cameras", &[("Host", &rebound)], b"");
    assert_eq!(st, 403);
    assert!(error_of(&b).contains("Host"));
    assert_eq!(s.request("GET", "/", &[("Host", &rebound)], b"").0, 403, "the page too");
    assert_eq!(s.request("GET", "/api/cameras", &[("Host", "127.0.0.1")], b"").0, 403, "without the port");
    let own = format!("http://127.0.0.1:{port}");
    assert_eq!(s.request("GET", "/api/cameras", &[("Origin", &own)], b"").0, 200);
    let local = format!("localhost:{port}");
    assert_eq!(s.request("GET", "/api/cameras", &[("Host", &local)], b"").0, 200);

    // Limits: a large body is refused before it is read; other methods and paths.
    let big = vec![b' '; 300 * 1024];
    assert_eq!(s.request("POST", "/api/measure", &[], &big).0, 413);
    assert_eq!(s.request("PUT", "/api/cameras", &[], b"").0, 405);
    assert_eq!(s.get("/api/nothing").0, 404);
    let (st, b) = s.get("/api/view?camera=room");
    assert_eq!(st, 400);
    assert!(error_of(&b).contains("recording"), "names the missing parameter");
}

/// A client that sends its request head slowly (a slow-loris) is cut off after the head's
/// time limit, and the server answers others meanwhile.
#[test]
fn a_request_head_that_never_ends_is_cut_off() {
    use std::io::{Read, Write};
    let f = fixture();
    let s = Server::start(&f.config, &f.dir.path().join("case"), None);
    let mut slow = std::net::TcpStream::connect(("127.0.0.1", s.port)).unwrap();
    slow.write_all(format!("GET /api/cameras HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nX-Slow: ", s.port).as_bytes()).unwrap();
    slow.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let started = Instant::now();
    assert_eq!(s.get("/api/cameras").0, 200, "others are answered while one is slow");
    let mut rest = Vec::new();
    let _ = slow.read_to_end(&mut rest);
    let waited = started.elapsed();
    assert!(waited < Duration::from_secs(15), "the slow head was cut off after {waited:?}");
    let text = String::from_utf8_lossy(&rest);
    assert!(rest.is_empty() || text.starts_with("HTTP/1.1 408"), "nothing served to it: {text}");
}

#[test]
fn only_the_watch_folder_is_reachable_and_nothing_else_is_opened() {
    let f = fixture();
    let case = f.dir.path().join("case");
    let s = Server::start(&f.config, &case, None);
    let list = s.json("/api/recordings?camera=room");
    let names: Vec<&str> = list.as_array().unwrap().iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["clip.mp4"], "links out of the folder, FIFOs and other files are not listed");
    let id = recording_id(&s);
    assert_eq!(id, recording_id(&s), "ids are stable");

    let outside = f.outside.join("secret.mp4");
    let trap = f.outside.join("trap.mp4");
    let tries = [
        "../outside/secret.mp4".to_string(),
        "..%2foutside%2fsecret.mp4".into(),
        "%2e%2e%2f%2e%2e%2fetc%2fpasswd".into(),
        "%252e%252e%252fsecret.mp4".into(),
        outside.display().to_string(),
        trap.display().to_string(),
        "trap.mp4".into(),
        "link-out.mp4".into(),
        "clip.mp4".into(),
        "/etc/passwd".into(),
        format!("{id}/../{id}"),
        format!("{id}%2f..%2f"),
        id.to_uppercase() + "0",
        "..".into(),
    ];
    for t in &tries {
        for ep in ["frame", "view", "position"] {
            let started = Instant::now();
            let (st, b) = s.get(&format!("/api/{ep}?camera=room&at=0&recording={t}"));
            assert_eq!(st, 404, "{ep} recording={t}: {}", String::from_utf8_lossy(&b));
            assert!(error_of(&b).contains("recording"));
            assert!(started.elapsed() < Duration::from_secs(5), "{t}: answered without opening anything");
        }
    }
    // A NUL byte never reaches a lookup.
    let (st, _) = s.get(&format!("/api/frame?camera=room&at=0&recording={id}%00"));
    assert!(st == 400 || st == 404, "{st}");
    let (st, _) = s.get("/api/frame?camera=room&at=0&recording=%ZZ");
    assert_eq!(st, 400);
    // Paths of the URL itself.
    for p in [
        "/../../etc/passwd",
        "/etc/passwd",
        "//etc/passwd",
        "/api/../etc/passwd",
        "/api/cameras/../../x",
        "/%2e%2e/%2e%2e/etc/passwd",
    ] {
        let (st, b) = s.get(p);
        assert_eq!(st, 404, "{p}: {}", String::from_utf8_lossy(&b));
        assert!(!String::from_utf8_lossy(&b).contains("root:"), "{p}");
    }
    // A camera that does not exist.
    let (st, b) = s.get(&format!("/api/frame?camera=..%2Froom&at=0&recording={id}"));
    assert_eq!(st, 404);
    assert!(error_of(&b).contains("camera"));
    // The FIFO was never opened (an open for reading would still block): it is still a FIFO,
    // and the server still answers.
    assert!(std::fs::metadata(&trap).unwrap().file_type().is_fifo_like());
    assert_eq!(s.get(&format!("/api/position?camera=room&at=0&recording={id}")).0, 200);
}

trait FifoLike {
    fn is_fifo_like(&self) -> bool;
}

impl FifoLike for std::fs::FileType {
    fn is_fifo_like(&self) -> bool {
        std::os::unix::fs::FileTypeExt::is_fifo(self)
    }
}

#[test]
fn every_endpoint_answers_and_pictures_are_extracts_bytes() {
    let f = fixture();
    let case = f.dir.path().join("case");
    let s = Server::start(&f.config, &case, None);
    let cams = s.json("/api/cameras");
    assert_eq!(cams[0]["name"], "room");
    assert_eq!(cams[0]["projection"], "equirect");
    let v = &cams[0]["views"][0];
    assert_eq!(
        (v["name"].as_str(), v["type"].as_str(), v["azimuth"].as_f64()),
        (Some("probe"), Some("flat"), Some(30.0))
    );
    assert_eq!(
        (v["elevation"].as_f64(), v["hfov"].as_f64(), &v["size"]),
        (Some(-10.0), Some(80.0), &json!([640, 360]))
    );
    let list = s.json("/api/recordings?camera=room");
    let r = &list[0];
    assert_eq!((r["frames"].as_u64(), r["duration"].as_f64()), (Some(20), Some(2.0)));
    for k in ["id", "name", "frames", "duration", "start_time"] {
        assert!(r.get(k).is_some(), "{k} in {r}");
    }
    let id = r["id"].as_str().unwrap();

    let out = f.dir.path().join("extract");
    run_ok(&[
        "extract",
        f.clip.to_str().unwrap(),
        "--at",
        "frame:13",
        "--config",
        f.config.to_str().unwrap(),
        "--camera",
        "room",
        "--out",
        out.to_str().unwrap(),
        "--ledger",
        out.join("l.jsonl").to_str().unwrap(),
    ]);
    let base = format!("camera=room&recording={id}");
    // The frame, by frame number and by time (13 at 10 fps is 1.3 s; 1.349 is still frame 13).
    let original = std::fs::read(out.join("frame_000013_original.png")).unwrap();
    for at in ["frame:13", "1.3", "00:00:01.349"] {
        let (st, hs, b) = s.request("GET", &format!("/api/frame?{base}&at={at}"), &[], b"");
        assert_eq!(st, 200, "{at}");
        assert!(hs.iter().any(|(k, v)| k == "content-type" && v == "image/png"));
        assert!(b == original, "at={at}: the frame is extract's frame_000013_original.png byte for byte");
    }
    let (_, other) = s.get(&format!("/api/frame?{base}&at=frame:12"));
    assert_ne!(other, original, "another frame is another picture");
    // Views: the configured ones, asked for by their parameters.
    let probe = std::fs::read(out.join("frame_000013_probe.png")).unwrap();
    let (st, b) = s.get(&format!("/api/view?{base}&at=frame:13&azimuth=30&elevation=-10&hfov=80&size=640x360"));
    assert_eq!(st, 200);
    assert!(b == probe, "/api/view is extract's view byte for byte");
    let tilted = std::fs::read(out.join("frame_000013_tilted.png")).unwrap();
    let (_, b) = s.get(&format!(
        "/api/view?{base}&at=frame:13&azimuth=-75.5&elevation=12&roll=8&hfov=50&size=320x240&interp=bilinear"
    ));
    assert!(b == tilted, "roll and interp too");
    // The preview is smaller and quick to send; not the evidence.
    let (st, hs, prev) = s.request(
        "GET",
        &format!("/api/view?{base}&at=frame:13&azimuth=30&elevation=-10&hfov=80&size=640x360&quality=preview"),
        &[],
        b"",
    );
    assert_eq!(st, 200);
    assert!(hs.iter().any(|(k, v)| k == "content-type" && v == "image/jpeg"));
    let small = image::load_from_memory(&prev).unwrap();
    assert_eq!((small.width(), small.height()), (320, 180));
    // Position: frame number, pts, time.
    let pos = s.json(&format!("/api/position?{base}&at=1.3"));
    assert_eq!((pos["index"].as_u64(), pos["time"].as_f64()), (Some(13), Some(1.3)));
    assert_eq!(pos["keyframe"].as_u64(), Some(8));
    assert_eq!(
        pos["wall_clock"], "2026-03-14T09:26:54.300Z",
        "the recorder's clock: creation_time (whole seconds in MP4) + 1.3 s"
    );
    assert!(pos["pts"].as_i64().is_some());
    // Footprint and aim: the view's centre is where aiming there gives the view's direction.
    let fp = s.json(&format!("/api/footprint?{base}&azimuth=30&elevation=-10&hfov=80&size=640x360"));
    let c = fp["centre"].as_array().unwrap();
    let (cu, cv) = (c[0].as_f64().unwrap(), c[1].as_f64().unwrap());
    assert!(
        (cu - 1024.0 * (30.0 / 360.0 + 0.5)).abs() < 1e-6 && (cv - 512.0 * (0.5 + 10.0 / 180.0)).abs() < 1e-6,
        "{cu},{cv}"
    );
    assert!(!fp["lines"].as_array().unwrap().is_empty());
    let aim = s.json(&format!("/api/aim?{base}&u={cu}&v={cv}"));
    assert!(
        (aim["azimuth"].as_f64().unwrap() - 30.0).abs() < 1e-6
            && (aim["elevation"].as_f64().unwrap() + 10.0).abs() < 1e-6,
        "{aim}"
    );
    let aim = s.json(&format!("/api/aim?{base}&on=view&u=320&v=180&azimuth=30&elevation=-10&hfov=80&size=640x360"));
    assert!((aim["azimuth"].as_f64().unwrap() - 30.0).abs() < 1e-6, "{aim}");
    // Errors name the parameter and the value.
    for (q, field, value) in [
        (format!("/api/frame?{base}&at=frame:999"), "at", "frame:999"),
        (format!("/api/frame?{base}&at=4:00"), "at", "4:00"),
        (format!("/api/view?{base}&at=0&azimuth=abc&hfov=80&size=640x360"), "azimuth", "abc"),
        (format!("/api/view?{base}&at=0&hfov=80&size=64"), "size", "64"),
        (format!("/api/view?{base}&at=0&interp=sharpest"), "interp", "sharpest"),
        (format!("/api/view?{base}&at=0&quality=best"), "quality", "best"),
    ] {
        let (st, b) = s.get(&q);
        assert_eq!(st, 400, "{q}");
        let e = error_of(&b);
        assert!(e.contains(field) && e.contains(value), "{q}: {e}");
    }
    // Bookmarks are kept in the case.
    let mark = json!({ "name": "suspect at door", "camera": "room", "recording": id, "frame": 13,
                       "view": { "azimuth": 30, "elevation": -10, "hfov": 80, "size": [640, 360] }, "note": "red cap" });
    let (st, listed) = s.post("/api/bookmarks", &mark);
    assert_eq!(st, 200, "{listed}");
    assert_eq!(s.json("/api/bookmarks")[0]["note"], "red cap");
    let kept: Value = serde_json::from_slice(&std::fs::read(case.join("bookmarks.json")).unwrap()).unwrap();
    assert_eq!(kept[0]["frame"], 13);
    let (st, e) = s.post("/api/bookmarks", &json!({ "name": "x", "camera": "room", "recording": id, "frame": "soon" }));
    assert_eq!(st, 400);
    assert!(e["error"].as_str().unwrap().contains("frame"));
    // … and deleted by number and name: a wrong name (the list changed) deletes nothing.
    let (st, _) = s.post("/api/bookmarks", &json!({ "name": "second", "camera": "room", "recording": id, "frame": 2 }));
    assert_eq!(st, 200);
    let (st, e) = s.post("/api/bookmarks", &json!({ "delete": 0, "name": "second" }));
    assert_eq!(st, 409, "{e}");
    assert_eq!(s.json("/api/bookmarks").as_array().unwrap().len(), 2);
    let (st, e) = s.post("/api/bookmarks", &json!({ "delete": 7, "name": "second" }));
    assert_eq!(st, 404, "{e}");
    let (st, left) = s.post("/api/bookmarks", &json!({ "delete": 0, "name": "suspect at door" }));
    assert_eq!(st, 200, "{left}");
    assert_eq!(left.as_array().unwrap().len(), 1);
    let kept: Value = serde_json::from_slice(&std::fs::read(case.join("bookmarks.json")).unwrap()).unwrap();
    assert_eq!(kept[0]["name"], "second");
}

/// The pixel of scene landmark `name` in the 1024×512 equirect frame.
fn landmark(scene: &Value, name: &str) -> [f64; 2] {
    let l = scene["landmarks"].as_array().unwrap().iter().find(|l| l["name"] == name).unwrap();
    [l["pixel"][0].as_f64().unwrap(), l["pixel"][1].as_f64().unwrap()]
}

fn without_image(mut v: Value) -> Value {
    v.as_object_mut().unwrap().remove("image");
    v
}

#[test]
fn measure_is_measure_json_and_export_verifies_and_reproduces() {
    let f = fixture();
    let case = f.dir.path().join("case");
    let key = f.dir.path().join("examiner.key");
    run_ok(&["keygen", key.to_str().unwrap()]);
    let s = Server::start(&f.config, &case, Some(&key));
    let id = recording_id(&s);
    let (feet, head) = (landmark(&f.scene, "pole 0 foot"), landmark(&f.scene, "pole 0 top"));

    // On the source frame: the same JSON as `measure --config --camera` on extract's frame.
    let body = json!({ "camera": "room", "recording": id, "at": "frame:4", "feet": feet, "head": head, "camera_height": 150.0 });
    let (st, m) = s.post("/api/measure", &body);
    assert_eq!(st, 200, "{m}");
    assert!((m["height"].as_f64().unwrap() - 180.0).abs() < 0.5, "{m}");
    let out = f.dir.path().join("extract");
    run_ok(&[
        "extract",
        f.clip.to_str().unwrap(),
        "--at",
        "frame:4",
        "--config",
        f.config.to_str().unwrap(),
        "--camera",
        "room",
        "--out",
        out.to_str().unwrap(),
        "--view",
        "probe",
        "--ledger",
        out.join("l.jsonl").to_str().unwrap(),
    ]);
    let pair = |p: [f64; 2]| format!("{},{}", p[0], p[1]);
    let cli = run_ok(&[
        "measure",
        out.join("frame_000004_original.png").to_str().unwrap(),
        "--config",
        f.config.to_str().unwrap(),
        "--camera",
        "room",
        "--feet",
        &pair(feet),
        "--head",
        &pair(head),
        "--camera-height",
        "150",
        "--json",
    ]);
    let cli: Value = serde_json::from_slice(&cli.stdout).unwrap();
    assert_eq!(without_image(m.clone()), without_image(cli), "POST /api/measure is measure --json");

    // On a view, with an object reference: the same as `measure --view …` on extract's view.
    let vbody = json!({ "camera": "room", "recording": id, "at": "frame:4", "feet": [300.5, 310.0], "head": [301.0, 120.25],
        "reference_base": [100.0, 330.0], "reference_top": [100.0, 200.0], "reference_height": 120.0, "click_sigma": 0.5,
        "view": { "azimuth": 30, "elevation": -10, "hfov": 80, "size": [640, 360] } });
    let (st, mv) = s.post("/api/measure", &vbody);
    assert_eq!(st, 200, "{mv}");
    let cli = run_ok(&[
        "measure",
        out.join("frame_000004_probe.png").to_str().unwrap(),
        "--view",
        "flat",
        "--azimuth",
        "30",
        "--elevation",
        "-10",
        "--hfov",
        "80",
        "--size",
        "640x360",
        "--feet",
        "300.5,310",
        "--head",
        "301,120.25",
        "--reference-base",
        "100,330",
        "--reference-top",
        "100,200",
        "--reference-height",
        "120",
        "--click-sigma",
        "0.5",
        "--json",
    ]);
    let cli: Value = serde_json::from_slice(&cli.stdout).unwrap();
    assert_eq!(without_image(mv), without_image(cli), "on a view too");
    let (st, e) = s.post(
        "/api/measure",
        &json!({ "camera": "room", "recording": id, "at": "frame:4", "feet": [1, 2], "head": "top" }),
    );
    assert_eq!(st, 400);
    assert!(e["error"].as_str().unwrap().contains("head"), "{e}");
    let (st, e) = s.post(
        "/api/measure",
        &json!({ "camera": "room", "recording": id, "at": "frame:4", "feet": [1, 2], "head": [1, 1] }),
    );
    assert_eq!(st, 400);
    assert!(e["error"].as_str().unwrap().contains("reference"), "{e}");

    // Export: the frame, two views and the measurement into the case, recorded and signed.
    let export = json!({ "camera": "room", "recording": id, "at": "frame:4", "note": "pole by the door",
        "views": [ { "name": "probe", "azimuth": 30, "elevation": -10, "hfov": 80, "size": [640, 360] },
                   { "name": "pole", "azimuth": 0, "elevation": -10, "hfov": 60, "size": [480, 480] } ],
        "measurement": { "feet": feet, "head": head, "camera_height": 150.0 } });
    let (st, r) = s.post("/api/export", &export);
    assert_eq!(st, 200, "{r}");
    assert_eq!(r["verification"]["ok"], true, "{r}");
    assert_eq!(r["verification"]["reproduced"], 3, "original and both views re-created: {r}");
    let files: Vec<String> =
        r["files"].as_array().unwrap().iter().map(|f| f["path"].as_str().unwrap().to_string()).collect();
    assert_eq!(files.len(), 5, "{files:?}");
    for p in &files {
        assert!(case.join(p).is_file(), "{p}");
    }
    let orig = files.iter().find(|p| p.ends_with("frame_000004_original.png")).unwrap();
    assert_eq!(std::fs::read(case.join(orig)).unwrap(), std::fs::read(out.join("frame_000004_original.png")).unwrap());
    let probe = files.iter().find(|p| p.ends_with("frame_000004_probe.png")).unwrap();
    assert_eq!(std::fs::read(case.join(probe)).unwrap(), std::fs::read(out.join("frame_000004_probe.png")).unwrap());
    let mj: Value = serde_json::from_slice(
        &std::fs::read(case.join(files.iter().find(|p| p.ends_with(".json")).unwrap())).unwrap(),
    )
    .unwrap();
    assert_eq!(without_image(mj), without_image(m.clone()));
    assert!(case.join(r["report"].as_str().unwrap()).is_file() && case.join("report.csv").is_file());
    let report = std::fs::read_to_string(case.join("report.html")).unwrap();
    assert!(
        report.contains("pole by the door") || report.contains("frame_000004_pole.png"),
        "the report names the export"
    );
    let ledger = case.join("ledger.jsonl");
    let public = format!("{}.pub", key.display());
    let v = run_ok(&["verify", ledger.to_str().unwrap(), "--reproduce", "--public-key", &public]);
    assert!(
        String::from_utf8_lossy(&v.stdout).contains("3 outputs re-created"),
        "{}",
        String::from_utf8_lossy(&v.stdout)
    );

    // The same export again: new names, nothing recorded is overwritten, still verifies.
    let (st, r2) = s.post("/api/export", &export);
    assert_eq!(st, 200, "{r2}");
    let again: Vec<&str> = r2["files"].as_array().unwrap().iter().map(|f| f["path"].as_str().unwrap()).collect();
    assert!(again.iter().all(|p| !files.contains(&p.to_string())), "{again:?}");
    assert!(again[0].ends_with("frame_000004_original-2.png"), "{again:?}");
    run_ok(&["verify", ledger.to_str().unwrap(), "--reproduce", "--public-key", &public]);
    // A tampered export is caught by the same check.
    std::fs::write(case.join(orig), b"not the frame").unwrap();
    assert!(!run(&["verify", ledger.to_str().unwrap(), "--public-key", &public]).status.success());
}

/// The daemon (`run --once`), `flatten VIDEO --config --camera --out`, `extract` and `serve`
/// give one frame's view the same bytes.
#[test]
fn one_route_for_video_frames() {
    let f = fixture();
    let cfg = f.config.to_str().unwrap();
    let d = f.dir.path();
    // Only the clip in the watch folder for the daemon (links and the FIFO go).
    for n in ["link-out.mp4", "trap.mp4", "notes.txt"] {
        std::fs::remove_file(f.watch.join(n)).unwrap();
    }
    run_ok(&["run", "--config", cfg, "--once"]);
    let daemon_dir = d.join("daemon/out/room/probe");
    let from_daemon = |index: u64| -> Vec<u8> {
        let suffix = format!("_{index:06}.png");
        let hit = std::fs::read_dir(&daemon_dir).unwrap().filter_map(|e| e.ok()).find(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            n.starts_with("clip") && n.ends_with(&suffix)
        });
        std::fs::read(
            hit.unwrap_or_else(|| panic!("daemon output for frame {index} in {}", daemon_dir.display())).path(),
        )
        .unwrap()
    };
    let flat_out = d.join("flatten-out");
    run_ok(&[
        "flatten",
        f.clip.to_str().unwrap(),
        "--config",
        cfg,
        "--camera",
        "room",
        "--out",
        flat_out.to_str().unwrap(),
    ]);
    let from_flatten = |index: u64| -> Vec<u8> {
        let suffix = format!("_{index:06}.png");
        let mut found = Vec::new();
        for e in walk(&flat_out) {
            let n = e.to_string_lossy().to_string();
            if n.contains("probe") && n.ends_with(&suffix) {
                found.push(e);
            }
        }
        assert_eq!(found.len(), 1, "{found:?}");
        std::fs::read(&found[0]).unwrap()
    };
    let case = d.join("case");
    let s = Server::start(&f.config, &case, None);
    let id = recording_id(&s);
    for index in [0u64, 9, 19] {
        let out = d.join(format!("extract-{index}"));
        run_ok(&[
            "extract",
            f.clip.to_str().unwrap(),
            "--at",
            &format!("frame:{index}"),
            "--config",
            cfg,
            "--camera",
            "room",
            "--view",
            "probe",
            "--out",
            out.to_str().unwrap(),
            "--ledger",
            out.join("l.jsonl").to_str().unwrap(),
        ]);
        let extract = std::fs::read(out.join(format!("frame_{index:06}_probe.png"))).unwrap();
        let (st, served) = s.get(&format!(
            "/api/view?camera=room&recording={id}&at=frame:{index}&azimuth=30&elevation=-10&hfov=80&size=640x360"
        ));
        assert_eq!(st, 200);
        let daemon = from_daemon(index);
        let flatten = from_flatten(index);
        assert!(extract == daemon, "frame {index}: extract and the daemon differ");
        assert!(extract == flatten, "frame {index}: extract and flatten VIDEO differ");
        assert!(extract == served, "frame {index}: extract and serve differ");
        run_ok(&["verify", out.join("l.jsonl").to_str().unwrap(), "--reproduce"]);
    }
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(walk(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

/// A dual fisheye's footprint is drawn in each lens that sees the view: both at the seam, one
/// in front of a lens.
#[test]
fn a_dual_fisheye_footprint_is_drawn_in_each_lens_that_sees_the_view() {
    let f = fixture();
    let config = f.dir.path().join("dual.toml");
    std::fs::write(
        &config,
        format!(
            "[daemon]\nledger = \"{0}/d/ledger.jsonl\"\noutput_dir = \"{0}/d/out\"\n\n[[camera]]\nname = \"theta\"\n\
             source = {{ watch = \"{1}\", pattern = \"clip.mp4\" }}\nprojection = \"dual-fisheye\"\n",
            f.dir.path().display(),
            f.watch.display()
        ),
    )
    .unwrap();
    let s = Server::start(&config, &f.dir.path().join("case"), None);
    let list = s.json("/api/recordings?camera=theta");
    let id = list[0]["id"].as_str().unwrap().to_string();
    let halves = |az: f64, hfov: f64| {
        let fp = s.json(&format!(
            "/api/footprint?camera=theta&recording={id}&azimuth={az}&elevation=0&hfov={hfov}&size=640x360"
        ));
        let w = fp["width"].as_f64().unwrap();
        let (mut left, mut right) = (0, 0);
        for line in fp["lines"].as_array().unwrap() {
            for p in line.as_array().unwrap() {
                if p[0].as_f64().unwrap() < w / 2.0 {
                    left += 1
                } else {
                    right += 1
                }
            }
        }
        (left, right)
    };
    // The border has 97 points; a narrow view on the seam lies in both lenses' overlap (each
    // lens sees 95° from its axis), so each lens shows all of it.
    let (l, r) = halves(90.0, 6.0);
    assert!(l >= 90 && r >= 90, "on the seam the whole outline is in both lenses: {l} points left, {r} right");
    let (l, r) = halves(0.0, 60.0);
    assert!(l >= 90 && r == 0, "in front of the first lens, in that lens only: {l} left, {r} right");
}
