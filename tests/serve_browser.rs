//! The examiner's walk-through in a real browser: Debian's `chromium`, driven by
//! `playwright-core` (pinned in `tests/browser/package-lock.json`, installed with `npm ci` by
//! `scripts/install-deps.sh` or here), through `tests/browser/walkthrough.js` against the real
//! server — open with the token, pick camera and recording, scrub, drag, click to aim,
//! measure a pole of known height (within 1 %), export; then `verify --reproduce` on the case
//! ledger. Screenshots of each step are kept in `target/serve-screenshots/`.

mod common;

use common::run_ok;
use common::serve_kit::{fixture, Server};
use std::path::Path;
use std::process::Command;

#[test]
fn the_examiners_walk_through_in_chromium() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let browser_dir = root.join("tests/browser");
    if !browser_dir.join("node_modules/playwright-core").is_dir() {
        let st = Command::new("npm")
            .args(["ci", "--no-audit", "--no-fund"])
            .current_dir(&browser_dir)
            .status()
            .expect("npm (make test installs it)");
        assert!(st.success(), "npm ci in tests/browser");
    }
    assert!(Path::new("/usr/bin/chromium").exists(), "Debian's chromium (scripts/install-deps.sh installs it)");
    let f = fixture();
    let case = f.dir.path().join("case");
    let key = f.dir.path().join("examiner.key");
    run_ok(&["keygen", key.to_str().unwrap()]);
    let s = Server::start(&f.config, &case, Some(&key));
    let url = format!("http://127.0.0.1:{}/?token={}", s.port, s.token);
    let scene = f.dir.path().join("scene.json");
    let shots = root.join("target/serve-screenshots");
    let _ = std::fs::remove_dir_all(&shots);
    let out = Command::new("node")
        .arg(browser_dir.join("walkthrough.js"))
        .args([url.as_str(), scene.to_str().unwrap(), shots.to_str().unwrap(), "180"])
        .output()
        .expect("node");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(out.status.success(), "walk-through failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    for step in ["opened", "picked", "scrubbed-frame-11", "dragged", "aimed-at-pole", "measured", "exported", "quad"] {
        let found = std::fs::read_dir(&shots)
            .unwrap()
            .flatten()
            .any(|e| e.file_name().to_string_lossy().ends_with(&format!("-{step}.png")));
        assert!(found, "screenshot of {step}");
    }
    let ledger = case.join("ledger.jsonl");
    let public = format!("{}.pub", key.display());
    let v = run_ok(&["verify", ledger.to_str().unwrap(), "--reproduce", "--public-key", &public]);
    let text = String::from_utf8_lossy(&v.stdout);
    assert!(text.contains("outputs re-created bit for bit"), "{text}");
    assert!(case.join("report.html").is_file());
}
