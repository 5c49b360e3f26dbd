//! Decoding only what the views need (`every = N`, `every_seconds`, `every = "keyframes"`):
//! the frames chosen, their numbers, times and output bytes are those of a full decode
//! filtered afterwards; `extract`'s positions are unchanged; every frame is still committed —
//! by its pixels when decoded, by its packet (as `ffprobe -show_data_hash` gives it) when not —
//! and both verifiers and frame proofs agree. The daemon path too.

mod common;

use common::{run_ok, tempdir};
use flat360::config::Every;
use flat360::media::selection::Selection;
use flat360::media::video::{frame_at, Decoder, FrameTarget, Item, OpenOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn ffmpeg(args: &[&str]) {
    let st =
        Command::new("ffmpeg").args(["-v", "error", "-y"]).args(args).status().expect("ffmpeg (make test installs it)");
    assert!(st.success(), "ffmpeg {args:?}");
}

/// A 60-frame rotating panorama: H.264 and HEVC with B-frames and a 10-frame GOP, and MJPEG.
fn clips(dir: &Path) -> Vec<PathBuf> {
    let eq = dir.join("eq.png");
    run_ok(&["synth", "-o", eq.to_str().unwrap(), "--size", "512x256", "--supersample", "1"]);
    let mut out = Vec::new();
    for (file, codec) in [
        ("h264.mp4", &["-c:v", "libx264", "-g", "10", "-bf", "2"][..]),
        (
            "hevc.mp4",
            &["-c:v", "libx265", "-x265-params", "keyint=10:min-keyint=10:bframes=2:log-level=error", "-tag:v", "hvc1"],
        ),
        ("mjpeg.avi", &["-c:v", "mjpeg", "-q:v", "3"]),
    ] {
        let p = dir.join(file);
        let mut a = vec![
            "-loop",
            "1",
            "-framerate",
            "30",
            "-i",
            eq.to_str().unwrap(),
            "-vf",
            "scroll=horizontal=0.01,format=yuv420p",
            "-frames:v",
            "60",
        ];
        a.extend_from_slice(codec);
        a.push(p.to_str().unwrap());
        ffmpeg(&a);
        out.push(p);
    }
    out
}

/// Frames by index: (decoded pixel hash, or None when skipped, time).
type Frames = BTreeMap<u64, (Option<String>, f64)>;

/// Every frame of a selected decode: index → (decoded pixel hash, or None when skipped, time);
/// whether frames were left undecoded and how many packets the decoder was given.
fn selected(p: &Path, rule: Every) -> (Frames, bool, u64) {
    let mut d = Decoder::open(p.to_str().unwrap(), &OpenOptions::default()).unwrap();
    d.select(Selection::new(vec![rule], 1));
    let skips = d.skips();
    let mut out = BTreeMap::new();
    while let Some(item) = d.next_item().unwrap() {
        let (index, entry) = match item {
            Item::Decoded(f, w) => {
                assert_eq!(w, Some(vec![true]), "frame {}: decoded only when wanted", f.index);
                (f.index, (Some(f.sha256()), f.time))
            }
            Item::Skipped(k) => (k.index, (None, k.time)),
        };
        assert!(out.insert(index, entry).is_none(), "frame {index} given twice");
    }
    assert!(d.damage.is_empty(), "{:?}", d.damage);
    (out, skips, d.packets_sent().unwrap_or(u64::MAX))
}

#[test]
fn decoding_only_what_is_wanted_keeps_numbering_times_and_pixels() {
    let dir = tempdir();
    for clip in clips(dir.path()) {
        // The reference: everything decoded, filtered afterwards.
        let mut full = Decoder::open(clip.to_str().unwrap(), &OpenOptions::default()).unwrap();
        let mut all = Vec::new();
        while let Some(f) = full.next_frame().unwrap() {
            all.push((f.index, f.sha256(), f.time, f.key));
        }
        assert_eq!(all.len(), 60);
        for rule in [Every::Keyframes, Every::Frames(7), Every::Seconds(0.5)] {
            let (got, skips, sent) = selected(&clip, rule);
            assert!(skips, "{}: {rule:?} leaves frames undecoded", clip.display());
            assert_eq!(got.keys().copied().collect::<Vec<_>>(), (0..60).collect::<Vec<_>>(), "every frame counted");
            let mut reference = Selection::new(vec![rule], 1);
            let mut decoded = 0;
            for (index, sha, time, key) in &all {
                let (hash, t) = &got[index];
                assert!((t - time).abs() < 1e-9, "frame {index}: time {t} vs {time}");
                let wanted = reference.choose(*index, *time, *key)[0];
                assert_eq!(hash.is_some(), wanted, "{} {rule:?}: frame {index} decoded iff wanted", clip.display());
                if let Some(h) = hash {
                    assert_eq!(h, sha, "frame {index}: the same pixels as a full decode");
                    decoded += 1;
                }
            }
            let intra_keys = rule == Every::Keyframes && clip.extension().unwrap() == "avi";
            assert!(decoded > 0 && (decoded < 60 || intra_keys), "{rule:?}: {decoded} decoded");
            // Between keyframes, the pictures nothing refers to (H.264 nal_ref_idc 0, HEVC
            // sub-layer non-reference ones) are not even given to the decoder unless wanted.
            assert!(sent >= decoded as u64, "{rule:?}: {sent} sent, {decoded} decoded");
            if rule == Every::Frames(7) && clip.extension().unwrap() == "mp4" {
                assert!(sent <= 54, "{}: {sent} of 60 packets sent for every 7th frame", clip.display());
            }
            // extract's positions are those of the full decode.
            let some = *got.iter().rev().find(|(_, (h, _))| h.is_some()).unwrap().0;
            let f = frame_at(clip.to_str().unwrap(), FrameTarget::Index(some)).unwrap();
            assert_eq!(Some(f.sha256()), got[&some].0, "extract --at frame:{some}");
        }
    }
}

fn config(dir: &Path, name: &str, every: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!("[[camera]]\nname = \"cam\"\n[[camera.view]]\nname = \"a\"\nsize = [256, 128]\n{every}\n"),
    )
    .unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The one frames sidecar a ledger names: (index, pts, sha256, packet).
fn sidecar(ledger: &Path) -> Vec<(u64, Option<i64>, String, bool)> {
    let text = std::fs::read_to_string(ledger).unwrap();
    let rec = text.lines().find(|l| l.contains("\"frames\":{")).expect("a frames record");
    let v: serde_json::Value = serde_json::from_str(rec).unwrap();
    let path = v["body"]["path"].as_str().unwrap();
    let side = std::fs::read_to_string(ledger.parent().unwrap().join(path)).unwrap();
    flat360::provenance::frames::parse_lines(&side)
        .unwrap()
        .into_iter()
        .map(|l| (l.index, l.pts, l.sha256, l.packet))
        .collect()
}

/// `ffprobe`'s SHA-256 of every video packet, by pts.
fn packet_hashes(clip: &Path) -> BTreeMap<i64, String> {
    let o = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v", "-show_packets", "-show_data_hash", "sha256"])
        .args(["-show_entries", "packet=pts,data_hash", "-of", "csv=p=0", s(clip)])
        .output()
        .unwrap();
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| {
            let (pts, h) = l.split_once(',')?;
            Some((pts.parse().ok()?, h.strip_prefix("SHA256:")?.to_string()))
        })
        .collect()
}

fn verify_both(ledger: &Path) {
    run_ok(&["verify", s(ledger)]);
    let py = Command::new("python3")
        .args([concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py"), s(ledger)])
        .output()
        .unwrap();
    assert!(py.status.success(), "verify_ledger.py: {}", String::from_utf8_lossy(&py.stderr));
}

#[test]
fn outputs_and_ledger_commitments_are_exact_when_frames_are_left_undecoded() {
    let dir = tempdir();
    let d = dir.path();
    let clip = &clips(d)[0];
    let packets = packet_hashes(clip);
    let flatten = |name: &str, every: &str| {
        let cfg = config(d, name, every);
        let (out, ledger) = (d.join(format!("out_{name}")), d.join(format!("{name}.jsonl")));
        run_ok(&["flatten", s(clip), "--config", s(&cfg), "--camera", "cam", "--out", s(&out), "--ledger", s(&ledger)]);
        let mut files: Vec<PathBuf> = std::fs::read_dir(out.join("a")).unwrap().map(|e| e.unwrap().path()).collect();
        files.sort();
        (files, ledger)
    };
    let (all_files, all_ledger) = flatten("all", "every = 1");
    let all_frames = sidecar(&all_ledger);
    assert!(all_frames.iter().all(|f| !f.3), "a full decode commits pixels only");
    for (name, every) in [("key", "every = \"keyframes\""), ("n7", "every = 7"), ("sec", "every_seconds = 0.5")] {
        let (files, ledger) = flatten(name, every);
        verify_both(&ledger);
        let frames = sidecar(&ledger);
        assert_eq!(frames.len(), 60, "{name}: every frame committed");
        let mut decoded = Vec::new();
        for (f, g) in frames.iter().zip(&all_frames) {
            assert_eq!((f.0, f.1), (g.0, g.1), "{name}: index and pts as a full decode");
            match f.3 {
                false => {
                    assert_eq!(f.2, g.2, "{name}: frame {} pixels", f.0);
                    decoded.push(f.0);
                }
                true => assert_eq!(Some(&f.2), packets.get(&f.1.unwrap()), "{name}: frame {} packet", f.0),
            }
        }
        // The outputs are the full run's files of exactly the decoded frames, byte for byte.
        assert!(!files.is_empty() && files.len() < 60, "{name}: {} outputs", files.len());
        let numbered: Vec<u64> = files
            .iter()
            .map(|p| p.file_stem().unwrap().to_str().unwrap().rsplit('_').next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(numbered, decoded, "{name}: an output for each decoded frame");
        for p in &files {
            let twin = all_files.iter().find(|a| a.file_name() == p.file_name()).unwrap();
            assert_eq!(std::fs::read(p).unwrap(), std::fs::read(twin).unwrap(), "{name}: {}", p.display());
        }
        // A frame not decoded is proven by its packet, a decoded one by its pixels.
        let skipped = frames.iter().find(|f| f.3).unwrap().0;
        for frame in [skipped, decoded[decoded.len() - 1]] {
            let proof = d.join(format!("{name}_{frame}.json"));
            run_ok(&[
                "ledger",
                "prove",
                s(&ledger),
                "--input",
                s(clip),
                "--frame",
                &frame.to_string(),
                "-o",
                s(&proof),
            ]);
            let said = String::from_utf8_lossy(&run_ok(&["ledger", "check-proof", s(&proof)]).stdout).into_owned();
            assert_eq!(said.contains("not been decoded"), frame == skipped, "{said}");
            let py = Command::new("python3")
                .args([concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py"), "--check-proof", s(&proof)])
                .output()
                .unwrap();
            assert!(py.status.success(), "{}", String::from_utf8_lossy(&py.stderr));
            // Claimed as pixels, a packet's hash is not in the tree.
            if frame == skipped {
                let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&proof).unwrap()).unwrap();
                v["frame"].as_object_mut().unwrap().remove("hashed");
                std::fs::write(&proof, serde_json::to_vec(&v).unwrap()).unwrap();
                assert!(!common::run(&["ledger", "check-proof", s(&proof)]).status.success());
            }
        }
    }
}

#[test]
fn the_daemon_flattens_a_watched_recording_at_its_keyframes() {
    let dir = tempdir();
    let d = dir.path();
    let clip = &clips(d)[0];
    let (watch, out, ledger) = (d.join("rec"), d.join("out"), d.join("ledger.jsonl"));
    std::fs::create_dir_all(&watch).unwrap();
    std::fs::copy(clip, watch.join("h264.mp4")).unwrap();
    let cfg = d.join("cameras.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daemon]\nledger = \"{}\"\noutput_dir = \"{}\"\nsettle_seconds = 0.2\npoll_seconds = 0.1\n\
             [[camera]]\nname = \"cam\"\nsource = {{ watch = \"{}\", pattern = \"*.mp4\" }}\n\
             [[camera.view]]\nname = \"a\"\nsize = [256, 128]\nevery = \"keyframes\"\n",
            ledger.display(),
            out.display(),
            watch.display()
        ),
    )
    .unwrap();
    run_ok(&["run", "--config", s(&cfg), "--once"]);
    let mut stills: Vec<String> = std::fs::read_dir(out.join("cam/a"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    stills.sort();
    let want: Vec<String> = (0..6).map(|k| format!("_{:06}.png", k * 10)).collect();
    assert_eq!(stills.len(), 6, "{stills:?}");
    for (s, w) in stills.iter().zip(&want) {
        assert!(s.ends_with(w), "{s} is keyframe {w}");
    }
    verify_both(&ledger);
    let frames = sidecar(&ledger);
    assert_eq!(frames.len(), 60);
    assert_eq!(frames.iter().filter(|f| !f.3).map(|f| f.0).collect::<Vec<_>>(), vec![0, 10, 20, 30, 40, 50]);
    // A bad value is one line naming the field and the value.
    std::fs::write(&cfg, std::fs::read_to_string(&cfg).unwrap().replace("every = \"keyframes\"", "every = \"keys\""))
        .unwrap();
    let o = common::run(&["check-config", s(&cfg)]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned() + &String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success() && err.contains("every") && err.contains("keys"), "{err}");
}
