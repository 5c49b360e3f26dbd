//! Golden images: a small rendered scene in every input projection, flattened into every view
//! type with every kernel, compared pixel for pixel with `tests/golden/<case>.png`.
//!
//! A mismatch writes the new output and an amplified difference image into
//! `tests/golden-mismatch/` for a person to look at. After an intended change, bless the new
//! outputs with `FLAT360_BLESS=1 cargo test --release --test golden` and review the diff.

mod common;

use common::{read, run_ok, tempdir};
use flat360::remap::Plane;
use std::path::{Path, PathBuf};

struct Case {
    name: &'static str,
    synth: &'static [&'static str],
    camera: &'static [&'static str],
    view: &'static [&'static str],
}

const FLAT: &[&str] = &["--azimuth", "30", "--elevation", "-20", "--hfov", "90", "--size", "160x120"];
const EQ: &[&str] = &["--size", "1024x512"];
const FE: &[&str] = &["--size", "512x512", "--camera-height", "280", "--projection", "fisheye"];

macro_rules! fisheye {
    ($name:literal, $lens:literal) => {
        Case {
            name: $name,
            synth: &["--size", "512x512", "--camera-height", "280", "--projection", "fisheye", "--lens", $lens],
            camera: &["--projection", "fisheye", "--lens", $lens],
            view: &["--azimuth", "30", "--elevation", "-35", "--hfov", "90", "--size", "160x120"],
        }
    };
}

fn cases() -> Vec<Case> {
    vec![
        Case { name: "equirect-flat-bicubic", synth: EQ, camera: &[], view: FLAT },
        Case {
            name: "equirect-tilted-flat",
            synth: &["--size", "1024x512", "--camera-pitch", "10", "--camera-roll", "-5"],
            camera: &["--camera-pitch", "10", "--camera-roll", "-5"],
            view: FLAT,
        },
        fisheye!("fisheye-equidistant-flat", "equidistant"),
        fisheye!("fisheye-equisolid-flat", "equisolid"),
        fisheye!("fisheye-stereographic-flat", "stereographic"),
        fisheye!("fisheye-orthographic-flat", "orthographic"),
        Case {
            name: "fisheye-kannala-brandt-flat",
            synth: &[
                "--size",
                "512x512",
                "--camera-height",
                "280",
                "--projection",
                "fisheye",
                "--lens",
                "kannala-brandt",
                "--kb",
                "0.02,-0.003,0.0005,-0.00003",
                "--fov",
                "190",
            ],
            camera: &[
                "--projection",
                "fisheye",
                "--lens",
                "kannala-brandt",
                "--kb",
                "0.02,-0.003,0.0005,-0.00003",
                "--fov",
                "190",
            ],
            view: &["--azimuth", "-60", "--elevation", "-10", "--hfov", "100", "--size", "160x120"],
        },
        Case {
            name: "dual-fisheye-overlap-flat",
            synth: &["--size", "1024x512", "--projection", "dual-fisheye"],
            camera: &["--projection", "dual-fisheye"],
            view: &["--azimuth", "90", "--elevation", "-10", "--hfov", "100", "--size", "160x120"],
        },
        Case {
            name: "flat-input-flat",
            synth: &["--size", "640x360", "--projection", "flat", "--fov", "100"],
            camera: &["--projection", "flat", "--fov", "100"],
            view: &["--azimuth", "10", "--elevation", "-5", "--hfov", "60", "--size", "160x120"],
        },
        Case {
            name: "cylindrical-input-flat",
            synth: &["--size", "1024x400", "--projection", "cylindrical"],
            camera: &["--projection", "cylindrical"],
            view: FLAT,
        },
        Case {
            name: "equirect-cylindrical",
            synth: EQ,
            camera: &[],
            view: &["--view", "cylindrical", "--size", "320x100"],
        },
        Case {
            name: "equirect-cylinder-flat",
            synth: EQ,
            camera: &[],
            view: &["--view", "cylinder-flat", "--azimuth", "-60", "--hfov", "100", "--size", "120x150"],
        },
        Case {
            name: "equirect-partial-equirect",
            synth: EQ,
            camera: &[],
            view: &["--view", "equirect", "--azimuth", "45", "--hfov", "120", "--size", "160x80"],
        },
        Case {
            name: "fisheye-equirect",
            synth: FE,
            camera: &["--projection", "fisheye"],
            view: &["--view", "equirect", "--size", "256x128"],
        },
        Case {
            name: "equirect-fisheye-view",
            synth: EQ,
            camera: &[],
            view: &["--view", "fisheye", "--elevation", "-90", "--hfov", "180", "--size", "128x128"],
        },
        Case {
            name: "equirect-flat-nearest",
            synth: EQ,
            camera: &[],
            view: &[
                "--azimuth",
                "30",
                "--elevation",
                "-20",
                "--hfov",
                "90",
                "--size",
                "160x120",
                "--interp",
                "nearest",
            ],
        },
        Case {
            name: "equirect-flat-bilinear",
            synth: EQ,
            camera: &[],
            view: &[
                "--azimuth",
                "30",
                "--elevation",
                "-20",
                "--hfov",
                "90",
                "--size",
                "160x120",
                "--interp",
                "bilinear",
            ],
        },
        Case {
            name: "equirect-flat-lanczos3",
            synth: EQ,
            camera: &[],
            view: &[
                "--azimuth",
                "30",
                "--elevation",
                "-20",
                "--hfov",
                "90",
                "--size",
                "160x120",
                "--interp",
                "lanczos3",
            ],
        },
        Case {
            name: "equirect-shrink-antialias-off",
            synth: EQ,
            camera: &[],
            view: &["--hfov", "150", "--size", "96x72", "--antialias", "off"],
        },
        Case {
            name: "equirect-shrink-antialias-auto",
            synth: EQ,
            camera: &[],
            view: &["--hfov", "150", "--size", "96x72", "--antialias", "auto"],
        },
    ]
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn diff_image(a: &Plane, b: &Plane) -> Plane {
    let data = a.data.iter().zip(&b.data).map(|(x, y)| ((*x as i32 - *y as i32).abs() * 8).min(255) as u8).collect();
    Plane { data, ..a.clone() }
}

#[test]
fn every_projection_and_kernel_matches_its_golden_image() {
    let bless = std::env::var_os("FLAT360_BLESS").is_some();
    let dir = tempdir();
    let mut failures = Vec::new();
    for case in cases() {
        let input = dir.path().join(format!("{}-input.png", case.name));
        let mut s = vec!["synth", "-o", input.to_str().unwrap(), "--supersample", "1"];
        s.extend_from_slice(case.synth);
        run_ok(&s);
        let out = dir.path().join(format!("{}.png", case.name));
        let mut f = vec!["flatten", input.to_str().unwrap(), "-o", out.to_str().unwrap()];
        f.extend_from_slice(case.camera);
        f.extend_from_slice(case.view);
        run_ok(&f);
        let got = read(&out);
        let golden = golden_dir().join(format!("{}.png", case.name));
        if bless {
            std::fs::copy(&out, &golden).unwrap();
            continue;
        }
        if !golden.exists() {
            failures.push(format!("{}: no golden image (bless with FLAT360_BLESS=1)", case.name));
            continue;
        }
        let want = read(&golden);
        if got != want {
            let keep = common::mismatch_dir();
            std::fs::copy(&out, keep.join(format!("{}.png", case.name))).unwrap();
            if (got.width, got.height) == (want.width, want.height) {
                let d = diff_image(&got, &want);
                flat360::media::still::write(&keep.join(format!("{}.diff.png", case.name)), &d, 95).unwrap();
            }
            failures.push(format!("{}: differs from its golden image (see tests/golden-mismatch/)", case.name));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
