//! A `flat360 serve` for the tests: a fixture (a synthetic room with a pole as an H.264
//! recording in a watch folder, things outside it that must stay unreachable) and the real
//! server on a free port with a small HTTP client.

use super::{run_ok, tempdir};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

pub fn ffmpeg(args: &[&str]) {
    let st =
        Command::new("ffmpeg").args(["-v", "error", "-y"]).args(args).status().expect("ffmpeg (make test installs it)");
    assert!(st.success(), "ffmpeg {args:?}");
}

/// A synthetic room with one pole of 180 cm at 300 cm, as a 20-frame H.264 recording (10 fps,
/// a keyframe every 8) with a red square moving one step per frame in the ceiling.
pub struct Fixture {
    pub dir: tempfile::TempDir,
    pub watch: PathBuf,
    pub outside: PathBuf,
    pub config: PathBuf,
    pub clip: PathBuf,
    pub scene: Value,
}

pub fn fixture() -> Fixture {
    let dir = tempdir();
    let d = dir.path();
    let (watch, outside) = (d.join("watch"), d.join("outside"));
    std::fs::create_dir_all(&watch).unwrap();
    std::fs::create_dir_all(&outside).unwrap();
    let scene_png = d.join("scene.png");
    let scene_json = d.join("scene.json");
    run_ok(&[
        "synth",
        "-o",
        scene_png.to_str().unwrap(),
        "--size",
        "1024x512",
        "--pole",
        "0,300,180",
        "--scene-json",
        scene_json.to_str().unwrap(),
    ]);
    let clip = watch.join("clip.mp4");
    ffmpeg(&[
        "-loop",
        "1",
        "-i",
        scene_png.to_str().unwrap(),
        "-f",
        "lavfi",
        "-i",
        "color=red:s=24x24",
        "-filter_complex",
        "[0][1]overlay=x='20+n*8':y=20",
        "-frames:v",
        "20",
        "-r",
        "10",
        "-c:v",
        "libx264",
        // One thread: the same bytes on any machine (x264's frame threads change its choices).
        "-threads",
        "1",
        "-g",
        "8",
        "-pix_fmt",
        "yuv420p",
        "-metadata",
        "creation_time=2026-03-14T09:26:53Z",
        clip.to_str().unwrap(),
    ]);
    // Things that must not be reachable: a recording outside, a link to it from inside, a
    // FIFO outside (opening it would block) and a link to that too; a file the pattern skips.
    std::fs::copy(&clip, outside.join("secret.mp4")).unwrap();
    std::os::unix::fs::symlink(outside.join("secret.mp4"), watch.join("link-out.mp4")).unwrap();
    let fifo = outside.join("trap.mp4");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    std::os::unix::fs::symlink(&fifo, watch.join("trap.mp4")).unwrap();
    std::fs::write(watch.join("notes.txt"), "not a recording").unwrap();
    let config = d.join("cameras.toml");
    std::fs::write(
        &config,
        format!(
            r#"[daemon]
ledger = "{0}/daemon/ledger.jsonl"
output_dir = "{0}/daemon/out"
cache_dir = "{0}/cache"

[[camera]]
name = "room"
source = {{ watch = "{1}", pattern = "*.mp4" }}
projection = "equirect"

[[camera.view]]
name = "probe"
azimuth = 30.0
elevation = -10.0
hfov = 80.0
size = [640, 360]

[[camera.view]]
name = "tilted"
azimuth = -75.5
elevation = 12.0
roll = 8.0
hfov = 50.0
size = [320, 240]
interp = "bilinear"
"#,
            d.display(),
            watch.display()
        ),
    )
    .unwrap();
    let scene = serde_json::from_slice(&std::fs::read(&scene_json).unwrap()).unwrap();
    Fixture { dir, watch, outside, config, clip, scene }
}

/// A running server; killed when dropped.
pub struct Server {
    child: Child,
    pub port: u16,
    pub token: String,
    pub first_line: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Server {
    pub fn start(config: &Path, case: &Path, key: Option<&Path>) -> Server {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_flat360"));
        cmd.args([
            "serve",
            "--config",
            config.to_str().unwrap(),
            "--listen",
            "127.0.0.1:0",
            "--case",
            case.to_str().unwrap(),
        ]);
        if let Some(k) = key {
            cmd.args(["--signing-key", k.to_str().unwrap()]);
        }
        let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().expect("start flat360 serve");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let line = line.trim_end().to_string();
        let rest =
            line.strip_prefix("flat360 serve: http://127.0.0.1:").unwrap_or_else(|| panic!("first line: {line:?}"));
        let (port, token) = rest.split_once("/?token=").expect("…/?token=");
        Server { child, port: port.parse().unwrap(), token: token.to_string(), first_line: line }
    }

    /// One request; `headers` replace the defaults (Host, the bearer token) when they name them.
    pub fn request(
        &self,
        method: &str,
        target: &str,
        headers: &[(&str, &str)],
        body: &[u8],
    ) -> (u16, Vec<(String, String)>, Vec<u8>) {
        let mut s = TcpStream::connect(("127.0.0.1", self.port)).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        let host = format!("127.0.0.1:{}", self.port);
        let auth = format!("Bearer {}", self.token);
        let mut all: Vec<(&str, &str)> = vec![("Host", &host), ("Authorization", &auth)];
        for (k, v) in headers {
            all.retain(|(a, _)| !a.eq_ignore_ascii_case(k));
            if !v.is_empty() {
                all.push((k, v));
            }
        }
        let mut req = format!("{method} {target} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n", body.len());
        for (k, v) in all {
            req.push_str(&format!("{k}: {v}\r\n"));
        }
        req.push_str("\r\n");
        s.write_all(req.as_bytes()).unwrap();
        s.write_all(body).unwrap();
        let mut raw = Vec::new();
        s.read_to_end(&mut raw).unwrap();
        let split = raw.windows(4).position(|w| w == b"\r\n\r\n").expect("a response head");
        let head = String::from_utf8_lossy(&raw[..split]).to_string();
        let mut lines = head.lines();
        let status: u16 = lines.next().unwrap().split(' ').nth(1).unwrap().parse().unwrap();
        let hs: Vec<(String, String)> = lines
            .filter_map(|l| l.split_once(':').map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string())))
            .collect();
        let mut body = raw[split + 4..].to_vec();
        if hs.iter().any(|(k, v)| k == "transfer-encoding" && v.contains("chunked")) {
            body = unchunk(&body);
        }
        (status, hs, body)
    }

    pub fn get(&self, target: &str) -> (u16, Vec<u8>) {
        let (s, _, b) = self.request("GET", target, &[], b"");
        (s, b)
    }

    pub fn json(&self, target: &str) -> Value {
        let (s, b) = self.get(target);
        assert_eq!(s, 200, "{target}: {}", String::from_utf8_lossy(&b));
        serde_json::from_slice(&b).unwrap()
    }

    pub fn post(&self, target: &str, body: &Value) -> (u16, Value) {
        let (s, _, b) =
            self.request("POST", target, &[("Content-Type", "application/json")], body.to_string().as_bytes());
        (s, serde_json::from_slice(&b).unwrap_or_else(|_| panic!("{target}: {}", String::from_utf8_lossy(&b))))
    }
}

fn unchunk(b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let nl = i + b[i..].windows(2).position(|w| w == b"\r\n").unwrap();
        let n = usize::from_str_radix(std::str::from_utf8(&b[i..nl]).unwrap().trim(), 16).unwrap();
        if n == 0 {
            break;
        }
        out.extend_from_slice(&b[nl + 2..nl + 2 + n]);
        i = nl + 2 + n + 2;
    }
    out
}
