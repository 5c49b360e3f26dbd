//! Video end to end: fixtures made by the tests with `synth` and Debian's `ffmpeg` (H.264 MP4,
//! H.265 MKV, MJPEG AVI, FFV1 MKV, a variable-frame-rate file whose timestamps start late),
//! loopback HTTP and RTSP streams, a stream that dies, damaged and unusable files.

mod common;

use common::{run, run_ok, tempdir};
use flat360::media::video::{frame_at, Decoder, FrameTarget, OpenOptions};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn ffmpeg(args: &[&str]) {
    let st =
        Command::new("ffmpeg").args(["-v", "error", "-y"]).args(args).status().expect("ffmpeg (make test installs it)");
    assert!(st.success(), "ffmpeg {args:?}");
}

/// A 2:1 panorama rendered by synth, turned into a rotating 30-frame clip by `scroll`.
fn fixtures(dir: &Path) -> Vec<(&'static str, PathBuf)> {
    let eq = dir.join("eq.png");
    run_ok(&["synth", "-o", eq.to_str().unwrap(), "--size", "512x256", "--supersample", "1"]);
    let src = [
        "-loop",
        "1",
        "-framerate",
        "30",
        "-i",
        eq.to_str().unwrap(),
        "-vf",
        "scroll=horizontal=0.01,format=yuv420p",
        "-frames:v",
        "30",
    ];
    let mut out = Vec::new();
    let mut make = |name: &'static str, file: &str, codec: &[&str]| {
        let p = dir.join(file);
        let mut a: Vec<&str> = src.to_vec();
        a.extend_from_slice(codec);
        a.push(p.to_str().unwrap());
        ffmpeg(&a);
        out.push((name, p));
    };
    make("h264", "clip_h264.mp4", &["-c:v", "libx264", "-g", "10", "-bf", "2"]);
    make("h265", "clip_h265.mkv", &["-c:v", "libx265", "-x265-params", "log-level=error:keyint=10"]);
    make("mjpeg", "clip_mjpeg.avi", &["-c:v", "mjpeg", "-q:v", "3"]);
    make("ffv1", "clip_ffv1.mkv", &["-c:v", "ffv1"]);
    // Variable frame rate, timestamps starting at 5 s.
    let vfr = dir.join("clip_vfr.mkv");
    ffmpeg(&[
        "-loop",
        "1",
        "-framerate",
        "30",
        "-i",
        eq.to_str().unwrap(),
        "-vf",
        "scroll=horizontal=0.01,format=yuv420p,setpts=(N+gt(N\\,12)*N)/30/TB",
        "-frames:v",
        "30",
        "-fps_mode",
        "passthrough",
        "-output_ts_offset",
        "5",
        "-c:v",
        "libx264",
        "-g",
        "8",
        vfr.to_str().unwrap(),
    ]);
    out.push(("vfr", vfr));
    out
}

/// Presentation times (s) of every frame as ffprobe reports them.
fn ffprobe_times(p: &Path) -> Vec<f64> {
    let o = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "frame=best_effort_timestamp_time",
            "-of",
            "csv=p=0",
        ])
        .arg(p)
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout).lines().filter_map(|l| l.trim().trim_end_matches(',').parse().ok()).collect()
}

fn decode_all(p: &Path) -> Vec<flat360::media::video::VideoFrame> {
    let mut d = Decoder::open(p.to_str().unwrap(), &OpenOptions::default()).unwrap();
    let mut v = Vec::new();
    while let Some(f) = d.next_frame().unwrap() {
        v.push(f);
    }
    assert!(d.damage.is_empty(), "{:?}", d.damage);
    v
}

#[test]
fn frame_counts_and_timestamps_are_preserved_and_extract_is_frame_exact() {
    let dir = tempdir();
    for (name, clip) in fixtures(dir.path()) {
        let frames = decode_all(&clip);
        let times = ffprobe_times(&clip);
        assert_eq!(frames.len(), 30, "{name}: frame count");
        assert_eq!(times.len(), 30, "{name}: ffprobe frame count");
        let t0 = times[0];
        for (f, t) in frames.iter().zip(&times) {
            assert!((f.time - (t - t0)).abs() < 1e-6, "{name}: frame {} at {} s, ffprobe {}", f.index, f.time, t - t0);
        }
        // Frame-exact positioning by index and by time agrees with the full decode.
        for k in [0usize, 1, 7, 13, 22, 29] {
            let by_index = frame_at(clip.to_str().unwrap(), FrameTarget::Index(k as u64)).unwrap();
            assert_eq!(by_index.sha256(), frames[k].sha256(), "{name}: frame:{k}");
            assert_eq!(by_index.index, k as u64);
            // A time inside the frame's presentation interval.
            let mid =
                if k + 1 < frames.len() { (frames[k].time + frames[k + 1].time) / 2.0 } else { frames[k].time + 0.001 };
            let by_time = frame_at(clip.to_str().unwrap(), FrameTarget::Seconds(mid)).unwrap();
            assert_eq!(by_time.sha256(), frames[k].sha256(), "{name}: --at {mid}");
        }
        // Flattening keeps every frame and the input's timing.
        let out = dir.path().join(format!("{name}_view.mkv"));
        run_ok(&["flatten", clip.to_str().unwrap(), "-o", out.to_str().unwrap(), "--size", "160x90", "-q"]);
        let out_times = ffprobe_times(&out);
        assert_eq!(out_times.len(), 30, "{name}: output frames");
        for (a, b) in out_times.iter().zip(&times) {
            assert!((a - out_times[0] - (b - t0)).abs() < 0.0015, "{name}: output timing {a} vs {b}");
        }
        let seq = dir.path().join(format!("{name}_%03d.png"));
        run_ok(&[
            "flatten",
            clip.to_str().unwrap(),
            "-o",
            seq.to_str().unwrap(),
            "--size",
            "64x32",
            "--every",
            "10",
            "-q",
        ]);
        for k in [0, 10, 20] {
            assert!(dir.path().join(format!("{name}_{k:03}.png")).exists(), "{name}: frame {k} image");
        }
        assert!(!dir.path().join(format!("{name}_005.png")).exists());
    }
}

#[test]
fn extract_writes_the_original_and_its_views_with_their_records() {
    let dir = tempdir();
    let clip = &fixtures(dir.path())[0].1;
    let cfg = dir.path().join("cameras.toml");
    let ledger = dir.path().join("ledger.jsonl");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nledger = \"{}\"\n[[camera]]\nname = \"room\"\n[[camera.view]]\nname = \"front\"\nsize = [160, 90]\n[[camera.view]]\nname = \"back\"\nazimuth = 180.0\nsize = [160, 90]\n",
            ledger.display()
        ),
    )
    .unwrap();
    let out = dir.path().join("case");
    run_ok(&[
        "extract",
        clip.to_str().unwrap(),
        "--at",
        "frame:13",
        "--config",
        cfg.to_str().unwrap(),
        "--camera",
        "room",
        "--out",
        out.to_str().unwrap(),
    ]);
    run_ok(&[
        "extract",
        clip.to_str().unwrap(),
        "--at",
        "00:00:00.450",
        "--config",
        cfg.to_str().unwrap(),
        "--camera",
        "room",
        "--out",
        out.to_str().unwrap(),
        "--view",
        "back",
    ]);
    for f in ["frame_000013_original.png", "frame_000013_front.png", "frame_000013_back.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // 0.450 s at 30 fps is frame 13 too: the same original bytes.
    let text = std::fs::read_to_string(&ledger).unwrap();
    assert_eq!(text.matches("\"kind\":\"extract\"").count(), 2);
    let out2 = run_ok(&["verify", ledger.to_str().unwrap(), "--reproduce"]);
    assert!(String::from_utf8_lossy(&out2.stdout).contains("outputs re-created bit for bit"));
    // The original equals FFmpeg's own decode of that frame.
    let ff = dir.path().join("ff13.png");
    ffmpeg(&["-i", clip.to_str().unwrap(), "-vf", "select=eq(n\\,13)", "-frames:v", "1", ff.to_str().unwrap()]);
    assert!(common::read(&ff) == common::read(&out.join("frame_000013_original.png")), "differs from ffmpeg's decode");
    // Past the end.
    let r = run(&[
        "extract",
        clip.to_str().unwrap(),
        "--at",
        "frame:30",
        "--config",
        cfg.to_str().unwrap(),
        "--camera",
        "room",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("past the end"));
}

#[test]
fn the_shared_test_room_video_flattens_and_extracts_like_ffmpeg() {
    let Some(mp4) = common::shared_data("equirect_testroom_1920.mp4") else { return };
    let dir = tempdir();
    let seq = dir.path().join("f_%06d.jpg");
    run_ok(&["flatten", mp4.to_str().unwrap(), "-o", seq.to_str().unwrap(), "--size", "320x180", "-q"]);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 360);
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[[camera]]\nname = \"room\"\n[[camera.view]]\nname = \"front\"\nsize = [320, 180]\n")
        .unwrap();
    for (at, sub) in [("00:00:05.010", "a"), ("frame:150", "b")] {
        run_ok(&[
            "extract",
            mp4.to_str().unwrap(),
            "--at",
            at,
            "--config",
            cfg.to_str().unwrap(),
            "--camera",
            "room",
            "--out",
            dir.path().join(sub).to_str().unwrap(),
        ]);
    }
    let a = std::fs::read(dir.path().join("a/frame_000150_original.png")).unwrap();
    let b = std::fs::read(dir.path().join("b/frame_000150_original.png")).unwrap();
    assert!(a == b);
    let ff = dir.path().join("ff150.png");
    ffmpeg(&["-i", mp4.to_str().unwrap(), "-vf", "select=eq(n\\,150)", "-frames:v", "1", ff.to_str().unwrap()]);
    assert!(common::read(&ff) == common::read(&dir.path().join("a/frame_000150_original.png")));
}

struct Server(std::process::Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn http_server(clip: &Path, port: u16) -> Server {
    let url = format!("http://127.0.0.1:{port}/cam.ts");
    let child = Command::new("ffmpeg")
        .args(["-v", "error", "-re", "-i"])
        .arg(clip)
        .args(["-c", "copy", "-f", "mpegts", "-listen", "1", &url])
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(700));
    Server(child)
}

#[test]
fn loopback_http_and_rtsp_streams_are_flattened_and_a_stream_that_dies_is_reported() {
    let dir = tempdir();
    let clips = fixtures(dir.path());
    let clip = &clips[0].1;
    // HTTP (MPEG-TS).
    let port = free_port();
    let _srv = http_server(clip, port);
    let out = dir.path().join("http.mp4");
    run_ok(&[
        "flatten",
        &format!("http://127.0.0.1:{port}/cam.ts"),
        "-o",
        out.to_str().unwrap(),
        "--size",
        "160x90",
        "-q",
    ]);
    let n = ffprobe_times(&out).len();
    assert!(n >= 25, "{n} frames from the HTTP stream");

    // RTSP, from GStreamer's RTSP server.
    let port = free_port();
    let mut child = Command::new("/usr/bin/python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/rtsp_server.py"))
        .arg(clip)
        .arg(port.to_string())
        .stdout(Stdio::piped())
        .spawn()
        .expect("the RTSP test server (make test installs GStreamer)");
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(child.stdout.take().unwrap()), &mut line).unwrap();
    let _rtsp = Server(child);
    assert_eq!(line.trim(), "ready");
    let out = dir.path().join("rtsp_%03d.png");
    run_ok(&[
        "flatten",
        &format!("rtsp://127.0.0.1:{port}/clip"),
        "-o",
        out.to_str().unwrap(),
        "--size",
        "160x90",
        "--max-frames",
        "20",
        "-q",
    ]);
    assert!(dir.path().join("rtsp_019.png").exists());

    // A stream that stops delivering: reported with the frames reached, exit status 3.
    let long = dir.path().join("long.mp4");
    ffmpeg(&["-stream_loop", "20", "-i", clip.to_str().unwrap(), "-c", "copy", long.to_str().unwrap()]);
    let port = free_port();
    let srv = http_server(&long, port);
    let pid = srv.0.id().to_string();
    let stopper = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(1500));
        let _ = Command::new("kill").args(["-STOP", &pid]).status();
    });
    let ledger = dir.path().join("l.jsonl");
    let r = run(&[
        "flatten",
        &format!("http://127.0.0.1:{port}/cam.ts"),
        "-o",
        dir.path().join("die.mkv").to_str().unwrap(),
        "--size",
        "160x90",
        "-q",
        "--timeout",
        "2",
        "--ledger",
        ledger.to_str().unwrap(),
    ]);
    stopper.join().unwrap();
    let _ = Command::new("kill").args(["-CONT", &srv.0.id().to_string()]).status();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(3), "{err}");
    assert!(err.contains("incomplete") && err.contains("frame"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    let text = std::fs::read_to_string(&ledger).unwrap();
    assert!(text.contains("\"kind\":\"error\"") && text.contains("\"kind\":\"summary\""));
    run_ok(&["verify", ledger.to_str().unwrap()]);
}

#[test]
fn damaged_and_unusable_inputs_are_reported() {
    let dir = tempdir();
    let clips = fixtures(dir.path());
    let o = dir.path().join("o.mkv");
    let o = o.to_str().unwrap();
    // No video stream.
    let audio = dir.path().join("audio.mkv");
    ffmpeg(&["-f", "lavfi", "-i", "sine=frequency=440:duration=1", audio.to_str().unwrap()]);
    let r = run(&["flatten", audio.to_str().unwrap(), "-o", o]);
    assert!(!r.status.success() && String::from_utf8_lossy(&r.stderr).contains("no video stream"));
    // Not a video at all.
    let junk = dir.path().join("junk.mp4");
    std::fs::write(&junk, b"definitely not a video").unwrap();
    let r = run(&["flatten", junk.to_str().unwrap(), "-o", o]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("junk.mp4") && !e.contains("panicked") && e.lines().count() == 1, "{e}");
    // Truncated (the index of an MP4 is at its end).
    let cut = dir.path().join("cut.mp4");
    let bytes = std::fs::read(&clips[0].1).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let r = run(&["flatten", cut.to_str().unwrap(), "-o", o]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("cut.mp4") && e.lines().count() == 1, "{e}");
    // Damaged in the middle: what can be decoded is flattened, the damage is named with its
    // frame numbers, recorded, and the exit status says it was incomplete.
    let ts = dir.path().join("clip.ts");
    ffmpeg(&["-i", clips[0].1.to_str().unwrap(), "-c", "copy", ts.to_str().unwrap()]);
    let mut b = std::fs::read(&ts).unwrap();
    let n = b.len();
    for x in &mut b[n * 2 / 5..n * 3 / 5] {
        *x = 0x5a;
    }
    let bad = dir.path().join("damaged.ts");
    std::fs::write(&bad, &b).unwrap();
    let ledger = dir.path().join("l.jsonl");
    let seq = dir.path().join("d_%03d.png");
    let r = run(&[
        "flatten",
        bad.to_str().unwrap(),
        "-o",
        seq.to_str().unwrap(),
        "--size",
        "64x32",
        "-q",
        "--ledger",
        ledger.to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(3), "{e}");
    assert!(e.contains("incomplete") && e.contains("frame"), "{e}");
    assert!(dir.path().join("d_000.png").exists(), "the good frames before the damage are flattened");
    let text = std::fs::read_to_string(&ledger).unwrap();
    assert!(text.contains("\"kind\":\"error\""));
    run_ok(&["verify", ledger.to_str().unwrap()]);
    // An unreachable stream.
    let port = free_port();
    let r = run(&["flatten", &format!("rtsp://127.0.0.1:{port}/none"), "-o", o, "--timeout", "2"]);
    let e = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && e.contains("cannot open") && e.lines().count() == 1, "{e}");
}

/// Decoded planes are read in FFmpeg's buffers where its rows are packed and copied out where
/// they are padded; both give exactly the pixels of FFmpeg's own decode.
#[test]
fn decoded_planes_equal_ffmpegs_decode_whether_shared_or_copied() {
    let dir = tempdir();
    for (w, h, shared) in [(512u32, 256u32, true), (200, 100, false)] {
        let clip = dir.path().join(format!("clip_{w}.mp4"));
        let size = format!("testsrc2=size={w}x{h}:rate=25");
        ffmpeg(&[
            "-f",
            "lavfi",
            "-i",
            &size,
            "-frames:v",
            "5",
            "-pix_fmt",
            "yuv420p",
            "-c:v",
            "libx264",
            clip.to_str().unwrap(),
        ]);
        let raw = Command::new("ffmpeg")
            .args(["-v", "error", "-i", clip.to_str().unwrap(), "-f", "rawvideo", "-pix_fmt", "yuv420p", "-"])
            .output()
            .unwrap()
            .stdout;
        let frames = decode_all(&clip);
        let frame_bytes = (w * h + 2 * w.div_ceil(2) * h.div_ceil(2)) as usize;
        assert_eq!(raw.len(), frames.len() * frame_bytes, "{w}x{h}: raw size");
        for (f, expect) in frames.iter().zip(raw.chunks_exact(frame_bytes)) {
            assert_eq!(f.planes[0].data.is_shared(), shared, "{w}x{h}: frame {}", f.index);
            let got: Vec<u8> = f.planes.iter().flat_map(|p| p.data.iter().copied()).collect();
            assert!(got == expect, "{w}x{h}: frame {} differs from ffmpeg's decode", f.index);
        }
    }
}

/// A time or index outside the recording, or an ambiguous time, is an error naming the
/// recording's duration and frame count — never the last frame returned without a word.
#[test]
fn extract_refuses_frames_that_are_not_there_and_ambiguous_times() {
    let dir = tempdir();
    let clip = &fixtures(dir.path())[0].1; // 30 frames at 30 fps: 1 s
    let src = clip.to_str().unwrap();
    let cfg = dir.path().join("cameras.toml");
    std::fs::write(&cfg, "[[camera]]\nname = \"room\"\n[[camera.view]]\nname = \"front\"\nsize = [64, 36]\n").unwrap();
    let out = dir.path().join("case");
    let extract = |at: &str| {
        run(&[
            "extract",
            src,
            "--at",
            at,
            "--config",
            cfg.to_str().unwrap(),
            "--camera",
            "room",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    for (at, wanted) in [
        ("00:00:20.000", "past the end: the recording lasts 00:00:01.000 (1.000 s, 30 frames)"),
        ("1.0", "past the end"),
        ("frame:30", "past the end: the recording lasts 00:00:01.000 (1.000 s, 30 frames)"),
        ("4:00", "ambiguous"),
        ("00:61:00", "expected HH:MM:SS.mmm"),
    ] {
        let o = extract(at);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "--at {at} succeeded");
        assert!(err.contains(wanted), "--at {at}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    }
    assert!(!out.join("frame_000029_original.png").exists(), "nothing written for a frame that is not there");
    let o = extract("00:00:00.999");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("frame_000029_original.png").exists());
    // The stream's own timestamps name frames too.
    let f13 = frame_at(src, FrameTarget::Index(13)).unwrap();
    let pts = f13.pts.unwrap();
    let by_pts = frame_at(src, FrameTarget::Pts(pts)).unwrap();
    assert_eq!((by_pts.index, by_pts.sha256()), (13, f13.sha256()));
    let err = frame_at(src, FrameTarget::Pts(pts + 1)).unwrap_err().to_string();
    assert!(err.contains("no frame has this timestamp") && err.contains(&format!("pts:{pts}")), "{err}");
    assert_eq!("pts:512".parse::<FrameTarget>().unwrap().to_string(), "pts:512");
    assert_eq!("4.5".parse::<FrameTarget>().unwrap().to_string(), "00:00:04.500");
    assert_eq!("01:02:03.250".parse::<FrameTarget>().unwrap(), FrameTarget::Seconds(3723.25));
}
