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
