//! Helpers shared by the integration tests: running the real binary, temporary folders,
//! image comparison, and an independent reference implementation of SPEC §2.

#![allow(dead_code)]

pub mod forge;
pub mod reference;
pub mod scenes;
pub mod serve_kit;

use flat360::remap::Plane;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `flat360` binary built for this test run.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_flat360"))
}

/// Runs the binary with `args`, returning its output.
pub fn run(args: &[&str]) -> Output {
    bin()
        .args(args)
        // A cache per test process: tables from another build must never answer for this one.
        .env("FLAT360_CACHE_DIR", std::env::temp_dir().join(format!("flat360-test-cache-{}", std::process::id())))
        .output()
        .expect("run flat360")
}

/// Runs the binary and asserts success.
pub fn run_ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(out.status.success(), "flat360 {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// A fresh temporary folder.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::tempdir().expect("temporary folder")
}

/// The shared sample data, when it is beside the checkout (it is in CI).
pub fn shared_data(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data").join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("note: {} not found; checking the project's own fixtures only", p.display());
        None
    }
}

/// Reads an image as RGB.
pub fn read(path: &Path) -> Plane {
    flat360::media::still::read(path).expect("readable image")
}

/// Peak signal-to-noise ratio in dB between two same-sized planes (∞ when identical).
pub fn psnr(a: &Plane, b: &Plane) -> f64 {
    assert_eq!((a.width, a.height, a.channels), (b.width, b.height, b.channels), "sizes differ");
    let se: f64 = a.data.iter().zip(&b.data).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum();
    let mse = se / a.data.len() as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
}

/// Where a test leaves images for a person to look at.
pub fn mismatch_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden-mismatch");
    std::fs::create_dir_all(&d).expect("mismatch folder");
    d
}
