//! Agreement with independent implementations on real and rendered images:
//! - the reference of `tests/common/reference.rs` (SPEC §2 written separately, float bilinear):
//!   PSNR ≥ 45 dB for `--interp bilinear --antialias off`;
//! - FFmpeg's `v360` filter (equirect → flat, whose conventions match SPEC §2): PSNR ≥ 30 dB
//!   (v360 computes its own tables and rounding; about 32–39 dB is expected).

mod common;

use common::reference::{flat_view, FisheyeRef, Source};
use common::{psnr, read, run_ok, shared_data, tempdir};
use std::path::Path;

fn flatten_bilinear(input: &Path, out: &Path, camera: &[&str], az: f64, el: f64, hfov: f64, size: &str) {
    let (az, el, hfov) = (az.to_string(), el.to_string(), hfov.to_string());
    let mut args = vec!["flatten", input.to_str().unwrap(), "-o", out.to_str().unwrap()];
    args.extend_from_slice(camera);
    args.extend_from_slice(&[
        "--azimuth",
        &az,
        "--elevation",
        &el,
        "--hfov",
        &hfov,
        "--size",
        size,
        "--interp",
        "bilinear",
        "--antialias",
        "off",
    ]);
    run_ok(&args);
}

fn check_against_reference(label: &str, input: &Path, camera: &[&str], model: &Source, views: &[(f64, f64)]) {
    let dir = tempdir();
    let src = read(input);
    for &(az, el) in views {
        let out = dir.path().join("view.png");
        flatten_bilinear(input, &out, camera, az, el, 90.0, "960x540");
        let ours = read(&out);
        let theirs = flat_view(&src, model, 960, 540, 90.0, az, el);
        let p = psnr(&ours, &theirs);
        eprintln!("reference agreement: {label} azimuth {az} elevation {el}: PSNR {p:.2} dB");
        if p < 45.0 {
            let keep = common::mismatch_dir();
            flat360::media::still::write(&keep.join(format!("{label}_{az}_{el}_ours.png")), &ours, 95).unwrap();
            flat360::media::still::write(&keep.join(format!("{label}_{az}_{el}_reference.png")), &theirs, 95).unwrap();
        }
        assert!(p >= 45.0, "{label} az {az} el {el}: PSNR {p:.2} dB < 45 (images in tests/golden-mismatch)");
    }
}

fn theta_lenses() -> Source {
    Source::Fisheyes(vec![
        FisheyeRef { cx: 462.0, cy: 480.0, radius: 462.0, fov: 190.0, yaw: 0.0, pitch: 0.0, roll: -90.0 },
        FisheyeRef { cx: 1460.0, cy: 474.0, radius: 460.0, fov: 190.0, yaw: 180.0, pitch: 0.0, roll: 90.0 },
    ])
}

const THETA_CONFIG: &str = r#"
[[camera]]
name = "theta"
projection = "dual-fisheye"
[[camera.lens]]
center = [462.0, 480.0]
radius = 462.0
fov = 190.0
yaw = 0.0
roll = -90.0
[[camera.lens]]
center = [1460.0, 474.0]
radius = 460.0
fov = 190.0
yaw = 180.0
roll = 90.0
[[camera.view]]
name = "v"
"#;

#[test]
fn equirect_agrees_with_the_reference() {
    let dir = tempdir();
    let synth = dir.path().join("eq.png");
    run_ok(&["synth", "-o", synth.to_str().unwrap(), "--size", "2048x1024"]);
    let views = [(0.0, 0.0), (120.0, -20.0), (-170.0, 10.0), (180.0, -60.0)];
    check_against_reference("synth-equirect", &synth, &[], &Source::Equirect, &views);
    if let Some(real) = shared_data("theta_s_equirect_jobsite.jpg") {
        check_against_reference("jobsite", &real, &[], &Source::Equirect, &views);
    }
    if let Some(real) = shared_data("equirect_testroom_2k.jpg") {
        check_against_reference("testroom", &real, &[], &Source::Equirect, &views);
    }
}

#[test]
fn ceiling_fisheye_agrees_with_the_reference() {
    let cam = ["--projection", "fisheye", "--lens", "equidistant", "--fov", "180", "--mount", "ceiling"];
    let views = [(0.0, -30.0), (90.0, -45.0), (200.0, -20.0), (0.0, -89.0)];
    let dir = tempdir();
    let synth = dir.path().join("fe.png");
    run_ok(&[
        "synth",
        "-o",
        synth.to_str().unwrap(),
        "--size",
        "1024x1024",
        "--camera-height",
        "280",
        "--projection",
        "fisheye",
    ]);
    let model = |w: f64| {
        Source::Fisheyes(vec![FisheyeRef {
            cx: w / 2.0,
            cy: w / 2.0,
            radius: w / 2.0,
            fov: 180.0,
            yaw: 0.0,
            pitch: -90.0,
            roll: 0.0,
        }])
    };
    check_against_reference("synth-fisheye", &synth, &cam, &model(1024.0), &views);
    if let Some(real) = shared_data("ceiling_fisheye_lunch.jpg") {
        check_against_reference("lunch", &real, &cam, &model(2048.0), &views);
    }
}

#[test]
fn theta_dual_fisheye_agrees_with_the_reference_including_the_blended_overlap() {
    let dir = tempdir();
    let cfg = dir.path().join("theta.toml");
    std::fs::write(&cfg, THETA_CONFIG).unwrap();
    let Some(real) = shared_data("theta_s_dualfisheye_kitchen.jpg") else { return };
    let src = read(&real);
    // Front, side (the blended overlap) and back.
    for &(az, el) in &[(0.0, 0.0), (90.0, 0.0), (180.0, -20.0), (-90.0, 30.0)] {
        let out = dir.path().join(format!("v{az}.png"));
        let toml = THETA_CONFIG.replace(
            "name = \"v\"",
            &format!("name = \"v\"\nazimuth = {az}\nelevation = {el}\nhfov = 90.0\nsize = [960, 540]\ninterp = \"bilinear\"\nantialias = \"off\""),
        );
        std::fs::write(&cfg, toml).unwrap();
        let outdir = dir.path().join(format!("out{az}"));
        run_ok(&[
            "flatten",
            real.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--camera",
            "theta",
            "--out",
            outdir.to_str().unwrap(),
        ]);
        std::fs::rename(outdir.join("v.png"), &out).unwrap();
        let ours = read(&out);
        let theirs = flat_view(&src, &theta_lenses(), 960, 540, 90.0, az, el);
        let p = psnr(&ours, &theirs);
        eprintln!("reference agreement: theta-s dual fisheye azimuth {az} elevation {el}: PSNR {p:.2} dB");
        assert!(p >= 45.0, "theta az {az}: PSNR {p:.2} dB < 45");
    }
}

fn ffmpeg_available() -> bool {
    std::process::Command::new("ffmpeg").arg("-version").output().map(|o| o.status.success()).unwrap_or(false)
}

#[test]
fn equirect_to_flat_agrees_with_ffmpeg_v360() {
    assert!(ffmpeg_available(), "ffmpeg is required (make test installs it: scripts/install-deps.sh)");
    let dir = tempdir();
    let synth = dir.path().join("eq.png");
    run_ok(&["synth", "-o", synth.to_str().unwrap(), "--size", "3840x1920"]);
    let mut inputs = vec![("synth", synth)];
    if let Some(real) = shared_data("theta_s_equirect_jobsite.jpg") {
        inputs.push(("jobsite", real));
    }
    let (w, h, hfov) = (1280u32, 720u32, 90.0f64);
    let vfov = 2.0 * ((hfov.to_radians() / 2.0).tan() * h as f64 / w as f64).atan().to_degrees();
    for (label, input) in inputs {
        for &(yaw, pitch) in &[(0.0, 0.0), (120.0, 0.0), (-60.0, -25.0)] {
            let ours_path = dir.path().join("ours.png");
            flatten_bilinear(&input, &ours_path, &[], yaw, pitch, hfov, &format!("{w}x{h}"));
            let theirs_path = dir.path().join("v360.png");
            let filter = format!(
                "format=rgb24,v360=input=e:output=flat:h_fov={hfov}:v_fov={vfov}:w={w}:h={h}:yaw={yaw}:pitch={pitch}:interp=linear"
            );
            let st = std::process::Command::new("ffmpeg")
                .args(["-v", "error", "-y", "-i", input.to_str().unwrap(), "-vf", &filter, "-frames:v", "1"])
                .arg(&theirs_path)
                .status()
                .unwrap();
            assert!(st.success(), "ffmpeg v360 failed");
            let p = psnr(&read(&ours_path), &read(&theirs_path));
            eprintln!("v360 agreement: {label} yaw {yaw} pitch {pitch}: PSNR {p:.2} dB");
            assert!(p >= 30.0, "{label} yaw {yaw} pitch {pitch}: PSNR {p:.2} dB against v360");
        }
    }
}
