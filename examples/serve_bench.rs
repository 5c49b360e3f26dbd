//! `make bench` (bench/serve.sh): `flat360 serve` over its HTTP API on this machine —
//! a changed view (new azimuth, elevation and hfov) of a frame already decoded, 1280×720
//! bicubic with its table built (p50/p95); the drag preview; a seek to another frame of a
//! 3840×1920 H.264 recording with a 2 s GOP until its first view is ready; playing (the next
//! frame's source picture and a preview, one after another).
//!
//! Usage: serve_bench BIN CONFIG CASE_DIR CAMERA [ROUNDS]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::Instant;

fn get(port: u16, token: &str, target: &str) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).expect("connect");
    let req = format!(
        "GET {target} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAuthorization: Bearer {token}\r\nConnection: close\r\n\r\n"
    );
    s.write_all(req.as_bytes()).expect("send");
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).expect("read");
    let status =
        String::from_utf8_lossy(&raw[..raw.len().min(12)]).split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = raw.windows(4).position(|w| w == b"\r\n\r\n").map(|p| raw[p + 4..].to_vec()).unwrap_or_default();
    (status, body)
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

/// A repeatable pseudo-random sequence (no dependency).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        eprintln!("usage: serve_bench BIN CONFIG CASE_DIR CAMERA [ROUNDS]");
        std::process::exit(2);
    }
    let rounds: usize = a.get(5).and_then(|r| r.parse().ok()).unwrap_or(40);
    let mut child = Command::new(&a[1])
        .args(["serve", "--config", &a[2], "--case", &a[3], "--listen", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start flat360 serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout")).read_line(&mut line).expect("first line");
    let rest = line.trim().strip_prefix("flat360 serve: http://127.0.0.1:").expect("first line");
    let (port, token) = rest.split_once("/?token=").expect("token");
    let port: u16 = port.parse().expect("port");
    let camera = &a[4];
    let (_, list) = get(port, token, &format!("/api/recordings?camera={camera}"));
    let list: serde_json::Value = serde_json::from_slice(&list).expect("recordings");
    let rec = list[0]["id"].as_str().expect("a recording").to_string();
    let frames = list[0]["frames"].as_u64().unwrap_or(1);
    let base = format!("camera={camera}&recording={rec}");
    let mut rng = Lcg(7);
    let view = |frame: u64, preview: bool, rng: &mut Lcg| -> f64 {
        let (az, el, hfov) = (rng.next() * 360.0 - 180.0, rng.next() * 60.0 - 30.0, 50.0 + rng.next() * 60.0);
        let q = if preview { "&quality=preview" } else { "" };
        let t = Instant::now();
        let (st, body) = get(port, token, &format!("/api/view?{base}&at=frame:{frame}&azimuth={az:.4}&elevation={el:.4}&hfov={hfov:.4}&size=1280x720&interp=bicubic{q}"));
        let ms = t.elapsed().as_secs_f64() * 1000.0;
        assert!(st == 200 && !body.is_empty(), "view: status {st}");
        ms
    };
    view(0, false, &mut rng); // decode frame 0, warm up
    let mut changed: Vec<f64> = (0..rounds).map(|_| view(0, false, &mut rng)).collect();
    let mut preview: Vec<f64> = (0..rounds).map(|_| view(0, true, &mut rng)).collect();
    // Seeks: frames spread over the recording, each far from the last (never cached).
    let mut seek = Vec::new();
    for k in 0..rounds.min(20) {
        let f = (k as u64 * 7919 + 37) % frames;
        seek.push(view(f, false, &mut rng));
    }
    // Playing: consecutive frames, each with the source picture the page shows (`max=1024`)
    // and a preview view, as the page's player asks for them.
    let mut play = Vec::new();
    let start = frames / 3;
    for f in start..(start + 60).min(frames) {
        let t = Instant::now();
        let (st, _) = get(port, token, &format!("/api/frame?{base}&at=frame:{f}&max=1024"));
        assert_eq!(st, 200, "frame {f}");
        view(f, true, &mut rng);
        play.push(t.elapsed().as_secs_f64() * 1000.0);
    }
    let _ = child.kill();
    let _ = child.wait();
    println!("flat360 serve over HTTP ({} rounds; ms)            p50      p95   target p95", rounds);
    println!(
        "  changed view, decoded frame, 1280x720 bicubic  {:7.1}  {:7.1}   <= 80",
        pct(&mut changed, 0.5),
        pct(&mut changed, 0.95)
    );
    println!(
        "  drag preview (640x360 bilinear JPEG)           {:7.1}  {:7.1}   <= 30",
        pct(&mut preview, 0.5),
        pct(&mut preview, 0.95)
    );
    println!(
        "  seek to another frame, first view ready        {:7.1}  {:7.1}   <= 300",
        pct(&mut seek, 0.5),
        pct(&mut seek, 0.95)
    );
    let (p50, p95) = (pct(&mut play, 0.5), pct(&mut play, 0.95));
    println!(
        "  playing: next frame, source picture + preview   {:7.1}  {:7.1}   ({:.1} frames/s at the median)",
        p50,
        p95,
        1000.0 / p50
    );
}
