//! `flat360 calibrate` against the truth: rendered ceiling fisheyes with known circles
//! (off-centre, cut off), lens models, fields of view and tilts, with noise, JPEG, a dark
//! scene and burnt-in text (targets: centre within 0.5 px, radius within 0.3 %, fov within
//! 1°, the lens model found); a dual-fisheye frame; a video; the command's JSON, camera block
//! and picture; bad input; and the real samples in ../shared/data giving plausible values.

#[path = "common/calibration_cases.rs"]
mod cases;
mod common;

use cases::{run, Case};
use common::{run as flat360, run_ok, shared_data, tempdir};
use flat360::calibrate::{calibrate, Brightness, Options};
use flat360::config::{CameraSpec, Config, LensField, LensKind, LensSpec, ProjectionKind};
use std::path::Path;

fn within_targets(c: &Case, lines: bool, verticals: bool) -> cases::Errors {
    let (_, e) = run(c, lines, verticals);
    assert!(e.center_px < 0.5, "{}: centre off by {:.3} px", c.name, e.center_px);
    assert!(e.radius_pct < 0.3, "{}: radius off by {:.3} %", c.name, e.radius_pct);
    if lines {
        assert!(e.fov_deg.abs() < 1.0, "{}: fov off by {:.2}° (σ {:.2})", c.name, e.fov_deg, e.fov_sigma);
        assert_eq!(e.lens_found, c.lens, "{}: lens model", c.name);
        // The one-sigma is honest: the truth is within 3 σ (or a tenth of a degree).
        assert!(
            e.fov_deg.abs() < (3.0 * e.fov_sigma).max(0.1),
            "{}: fov {:+.2}° σ {:.2}",
            c.name,
            e.fov_deg,
            e.fov_sigma
        );
    }
    if verticals {
        assert!(e.tilt_deg < 2.0, "{}: tilt off by {:.2}° (σ {:.2})", c.name, e.tilt_deg, e.tilt_sigma);
    }
    e
}

#[test]
fn an_off_centre_equidistant_circle_fov_and_model_are_found() {
    within_targets(&Case::new("equidistant 185", LensKind::Equidistant, 185.0), true, true);
}

#[test]
fn a_circle_cut_off_by_the_frame_under_noise_and_jpeg() {
    let c = Case {
        center: [512.7, 300.2],
        radius: 420.0,
        noise: 4.0,
        jpeg: Some(75),
        ..Case::new("equisolid 200, cut off, noise + JPEG", LensKind::Equisolid, 200.0)
    };
    let e = within_targets(&c, true, false);
    assert!(e.radius_sigma_pct > 0.0 && e.center_sigma > 0.0);
}

#[test]
fn a_dark_scene_with_burnt_in_text() {
    let c = Case { light: 0.3, noise: 2.0, text: true, ..Case::new("dark, text", LensKind::Equidistant, 180.0) };
    within_targets(&c, false, false);
}

#[test]
fn kannala_brandt_coefficients_are_fitted_from_the_lines() {
    // A lens between equidistant and equisolid, as OpenCV's fisheye calibration gives them.
    let c = Case {
        k: Some([-0.03, 0.002, 0.0, 0.0]),
        extra_lines: true,
        ..Case::new("kannala-brandt 190", LensKind::KannalaBrandt, 190.0)
    };
    let (cal, e) = run(&c, true, true);
    let fit = cal.lens_fit.as_ref().expect("fitted");
    let (k, ks) = (fit.k.expect("k"), fit.k_sigma.expect("k_sigma"));
    assert!(fit.k_fitted >= 1 && ks[0] > 0.0, "{fit:?}");
    // The mapping θ(r) is what the lines fix (k1 alone stands in for k1 and k2 when the lines
    // do not support two): within about a degree over the whole circle.
    assert!(e.theta_deg < 1.5, "θ(r) off by {:.3}° ({k:?})", e.theta_deg);
    assert!(
        e.fov_deg.abs() < 1.0 && e.fov_deg.abs() < (3.0 * e.fov_sigma).max(0.1),
        "fov {:+.2}° σ {:.2}",
        e.fov_deg,
        e.fov_sigma
    );
    assert!(k[0] < 0.0, "k1 {} ± {}: the lens squeezes the rim", k[0], ks[0]);
    // The camera block carries them, and builds.
    let spec = cal.spec();
    assert_eq!(spec.k, Some(k));
    assert_eq!(spec.k_sigma, Some(ks));
    assert!(e.tilt_deg < 2.0, "tilt {:.2}°", e.tilt_deg);
    // `-o camera.toml` writes them in the camera block, which the configuration reads back.
    let text = flat360::cmds::calibrate::camera_toml(&cal, "kb", Path::new("kb.png"));
    let cfg = Config::parse(&text, Path::new("camera.toml")).expect("parses");
    let cam = &cfg.camera[0];
    assert_eq!(cam.lens, Some(LensField::Model(LensKind::KannalaBrandt)), "{text}");
    let written = cam.k.expect("k written");
    assert!((0..4).all(|j| (written[j] - k[j]).abs() < 1e-6), "{text}");
    assert!(cam.k_sigma.is_some_and(|s| (s[0] - ks[0]).abs() < 1e-6), "{text}");
}

#[test]
fn measure_propagates_the_fitted_kannala_brandt_coefficients() {
    use flat360::geometry::Vec3;
    use flat360::measure::{measure_with_model, Click, Reference, Request};
    let c = Case {
        k: Some([-0.03, 0.002, 0.0, 0.0]),
        extra_lines: true,
        ..Case::new("kannala-brandt 190", LensKind::KannalaBrandt, 190.0)
    };
    let (cal, _) = run(&c, true, false);
    let spec = cal.spec();
    // Pole 1 (120 cm at x 200, z 150), its foot and top where the true camera sees them.
    let truth = c.camera();
    let px = |y: f64| {
        let p = cases::scene().pixel_of(&truth, Vec3::new(200.0, y, 150.0)).expect("seen");
        Click { u: p[0], v: p[1] }
    };
    let req = Request {
        feet: px(0.0),
        head: px(120.0),
        reference: Reference::CameraHeight { height: 150.0, sigma: 0.0 },
        verticals: Vec::new(),
        click_sigma: 0.5,
    };
    assert!(spec.k_correlation.as_ref().is_some_and(|m| m.len() == 2), "{:?}", spec.k_correlation);
    let uncorrelated = CameraSpec { k_correlation: None, ..spec.clone() };
    let with_k = measure_with_model(&uncorrelated, c.size[0], c.size[1], &req).expect("measures");
    let without_k =
        measure_with_model(&CameraSpec { k_sigma: None, ..uncorrelated.clone() }, c.size[0], c.size[1], &req)
            .expect("measures");
    let (a, b) = (with_k.contributions.lens, without_k.contributions.lens);
    assert!(a > b * 1.01 && b > 0.0, "lens contribution with k_sigma {a:.3} cm, without {b:.3} cm");
    // The fov and k1 the lines fit trade off against each other: with their correlation the
    // lens's share is not the sum of both.
    let full = measure_with_model(&spec, c.size[0], c.size[1], &req).expect("measures");
    let l = full.contributions.lens;
    assert!((l - a).abs() > 0.05 * a && l > 0.0, "lens share {l:.3} cm with the correlation, {a:.3} cm without");
    assert!((full.height - 120.0).abs() < 3.0 * full.height_sigma, "{:.2} ± {:.2}", full.height, full.height_sigma);
}

#[test]
fn a_tilted_stereographic_lens_is_levelled() {
    let c = Case { pitch: 8.0, roll: -5.0, ..Case::new("stereographic 160, pitch 8", LensKind::Stereographic, 160.0) };
    let e = within_targets(&c, true, true);
    assert!((e.tilt_true - 8.0).abs() < 1e-6);
}

#[test]
fn both_circles_of_a_dual_fisheye_frame() {
    let lens = |center: [f64; 2], radius: f64, yaw: f64| LensSpec {
        center: Some(center),
        radius: Some(radius),
        fov: Some(195.0),
        yaw: Some(yaw),
        ..LensSpec::default()
    };
    let spec = CameraSpec {
        projection: Some(ProjectionKind::DualFisheye),
        lens: Some(LensField::Lenses(vec![lens([236.4, 250.8], 226.0, 0.0), lens([722.9, 246.1], 224.5, 180.0)])),
        ..CameraSpec::default()
    };
    let camera = spec.build(960, 500).unwrap();
    let img = cases::scene().render(&camera, 2);
    let opts = Options { projection: ProjectionKind::DualFisheye, ..Options::default() };
    let cal = calibrate(&Brightness::of_plane(&img), &opts).unwrap();
    for (c, (centre, r)) in cal.circles.iter().zip([([236.4, 250.8], 226.0), ([722.9, 246.1], 224.5)]) {
        let off = (c.center[0] - centre[0]).hypot(c.center[1] - centre[1]);
        assert!(off < 0.5, "centre {:?} vs {centre:?}", c.center);
        assert!((c.radius - r).abs() / r < 0.003, "radius {} vs {r}", c.radius);
    }
}

fn json(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn the_command_prints_json_writes_a_camera_block_and_a_picture() {
    let dir = tempdir();
    let d = |n: &str| dir.path().join(n).to_string_lossy().to_string();
    run_ok(&[
        "synth",
        "-o",
        &d("f.png"),
        "--projection",
        "fisheye",
        "--size",
        "800x600",
        "--center",
        "401.2,297.7",
        "--radius",
        "330",
        "--fov",
        "190",
        "--lens",
        "equisolid",
        "--camera-pitch",
        "3",
    ]);
    let out = run_ok(&[
        "calibrate",
        &d("f.png"),
        "--json",
        "-o",
        &d("camera.toml"),
        "--annotate",
        &d("a.png"),
        "--vertical",
        "100,300,120,310",
        // The fov is not measured (lines found automatically: tests/calibrate_lines.rs).
        "--no-auto-lines",
    ]);
    let j = json(&out);
    for k in ["center", "radius", "fov", "lens", "camera_pitch", "camera_roll"] {
        assert!(j.get(k).is_some(), "{k} missing in {j}");
        assert!(j.get(format!("{k}_sigma")).is_some(), "{k}_sigma missing in {j}");
    }
    let c = j["center"].as_array().unwrap();
    assert!((c[0].as_f64().unwrap() - 401.2).abs() < 0.5 && (c[1].as_f64().unwrap() - 297.7).abs() < 0.5, "{j}");
    assert!((j["radius"].as_f64().unwrap() - 330.0).abs() < 1.0, "{j}");
    assert_eq!(j["fov_measured"], false);
    // The camera block is what the configuration accepts, and what was found.
    let text = std::fs::read_to_string(d("camera.toml")).unwrap();
    let cfg = Config::parse(&text, Path::new("camera.toml")).unwrap();
    assert_eq!(cfg.camera.len(), 1);
    assert_eq!(cfg.camera[0].name.as_deref(), Some("f"));
    // The uncertainties are fields too, for `measure` to propagate; the fov was not measured.
    let cam = &cfg.camera[0];
    assert!(cam.center_sigma.is_some() && cam.radius_sigma.is_some(), "{text}");
    assert!(cam.camera_pitch_sigma.is_some() && cam.camera_roll_sigma.is_some(), "{text}");
    assert_eq!(cam.fov_sigma, None);
    let r_sigma = j["radius_sigma"].as_f64().unwrap();
    assert!((cam.radius_sigma.unwrap() - r_sigma).abs() < 1e-3, "{text} vs {j}");
    // Pasted under a [daemon] table, check-config accepts it.
    let full = format!("[daemon]\nledger = \"{}\"\noutput_dir = \"{}\"\n\n{text}", d("ledger.jsonl"), d("out"));
    std::fs::write(d("flat360.toml"), full).unwrap();
    let ok = run_ok(&["check-config", &d("flat360.toml")]);
    assert!(String::from_utf8_lossy(&ok.stdout).starts_with("ok:"));
    let pic = common::read(Path::new(&d("a.png")));
    assert_eq!((pic.width, pic.height), (800, 600));
    // The circle is drawn green where it was found.
    let on = pic.pixel((401.2f64 + 330.0) as u32, 297);
    assert!(on[1] > 200 && on[0] < 80, "no circle drawn at its right end: {on:?}");
}

#[test]
fn a_video_is_calibrated_from_its_brightest_frames() {
    let dir = tempdir();
    let d = |n: &str| dir.path().join(n).to_string_lossy().to_string();
    run_ok(&[
        "synth",
        "-o",
        &d("f.png"),
        "--projection",
        "fisheye",
        "--size",
        "640x480",
        "--center",
        "322.3,238.6",
        "--radius",
        "250",
    ]);
    // One second that fades in from black: the first frames show no circle at all.
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-loop", "1", "-i", &d("f.png"), "-t", "1", "-r", "25", "-vf"])
        .args(["fade=in:0:15,format=yuv420p", "-c:v", "libx264", "-crf", "18", &d("f.mp4")])
        .status()
        .expect("ffmpeg (make test installs it)");
    assert!(st.success());
    let j = json(&run_ok(&["calibrate", &d("f.mp4"), "--json", "--frames", "10"]));
    let c = j["center"].as_array().unwrap();
    assert!((c[0].as_f64().unwrap() - 322.3).abs() < 0.5 && (c[1].as_f64().unwrap() - 238.6).abs() < 0.5, "{j}");
    assert!((j["radius"].as_f64().unwrap() - 250.0).abs() < 0.75, "{j}");
    assert!(j["frame"].as_str().unwrap().starts_with("brightest of 10"), "{j}");
}

fn fails_cleanly(args: &[&str], expect: &str) {
    let out = flat360(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "flat360 {args:?} should fail");
    assert!(!err.contains("panicked"), "flat360 {args:?} panicked: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "flat360 {args:?}: expected one line, got {err:?}");
    assert!(lines[0].contains(expect), "flat360 {args:?}: {:?} does not mention {expect:?}", lines[0]);
}

#[test]
fn bad_input_is_one_line_naming_what_to_give() {
    let dir = tempdir();
    let d = |n: &str| dir.path().join(n).to_string_lossy().to_string();
    fails_cleanly(&["calibrate", "/no/such/frame.jpg"], "/no/such/frame.jpg");
    // An equirectangular frame has no dark surround: say so, and what to give instead.
    run_ok(&["synth", "-o", &d("e.png"), "--size", "400x200", "--supersample", "1"]);
    fails_cleanly(&["calibrate", &d("e.png")], "--center X,Y --radius PX");
    run_ok(&["synth", "-o", &d("f.png"), "--projection", "fisheye", "--size", "400x400", "--supersample", "1"]);
    fails_cleanly(&["calibrate", &d("f.png"), "--line", "10,10:20,20"], "--line[0]");
    fails_cleanly(&["calibrate", &d("f.png"), "--line", "10,10:20,x:30,30"], "--line");
    fails_cleanly(&["calibrate", &d("f.png"), "--vertical", "10,10,900,20"], "--vertical[0]");
    fails_cleanly(&["calibrate", &d("f.png"), "--projection", "equirect"], "--projection");
    fails_cleanly(&["calibrate", &d("f.png"), "--center", "200,200"], "--radius");
    fails_cleanly(&["calibrate", &d("f.png"), "--fov", "400"], "--fov");
    fails_cleanly(&["calibrate", &d("f.png"), "--annotate", &d("a.xyz")], "--annotate");
    // Kannala–Brandt coefficients come from lines.
    fails_cleanly(&["calibrate", &d("f.png"), "--lens", "kannala-brandt"], "give --line");
    // Given instead of found, the circle is used as it is.
    let j = json(&run_ok(&["calibrate", &d("f.png"), "--center", "200,200", "--radius", "199", "--json"]));
    assert_eq!(j["circles_found"], false);
    assert_eq!(j["radius"], 199.0);
}

#[test]
fn the_real_ceiling_fisheye_gives_a_plausible_circle() {
    let Some(p) = shared_data("ceiling_fisheye_lunch.jpg") else { return };
    let dir = tempdir();
    let ann = dir.path().join("ceiling.png");
    let j = json(&run_ok(&["calibrate", p.to_str().unwrap(), "--json", "--annotate", ann.to_str().unwrap()]));
    let c = j["center"].as_array().unwrap();
    // The 2048² frame holds a circle touching its sides (the burnt-in time in a corner).
    assert!((c[0].as_f64().unwrap() - 1024.0).abs() < 10.0 && (c[1].as_f64().unwrap() - 1024.0).abs() < 10.0, "{j}");
    assert!((j["radius"].as_f64().unwrap() - 1024.0).abs() < 20.0, "{j}");
    assert!(j["rms_px"].as_f64().unwrap() < 1.0, "{j}");
}

#[test]
fn the_real_theta_s_dual_fisheye_gives_plausible_circles() {
    let Some(p) = shared_data("theta_s_dualfisheye_kitchen.jpg") else { return };
    let j = json(&run_ok(&[
        "calibrate",
        p.to_str().unwrap(),
        "--projection",
        "dual-fisheye",
        "--lens-roll=-90,90",
        "--json",
    ]));
    let lenses = j["lenses"].as_array().unwrap();
    assert_eq!(lenses.len(), 2);
    // SPEC §3's hand-measured values: (462, 480) r 462 and (1460, 474) r 460.
    for (l, (cx, cy, r)) in lenses.iter().zip([(462.0, 480.0, 462.0), (1460.0, 474.0, 460.0)]) {
        let c = l["center"].as_array().unwrap();
        assert!((c[0].as_f64().unwrap() - cx).abs() < 15.0 && (c[1].as_f64().unwrap() - cy).abs() < 15.0, "{l}");
        assert!((l["radius"].as_f64().unwrap() - r).abs() < 10.0, "{l}");
    }
    // The overlap aligns the lenses: SPEC's 190° leaves the scene doubled several degrees
    // apart at azimuth +90°; what remains after is small (parallax of near objects).
    let a = &j["alignment"];
    let fov = lenses[0]["fov"].as_f64().unwrap();
    assert!((190.0..203.0).contains(&fov), "fov {fov}: {a}");
    let before = a["misalignment_before"]["deg"].as_f64().unwrap();
    let after = a["misalignment_after"]["deg"].as_f64().unwrap();
    assert!(before > 4.0 && after < before / 3.0, "misalignment {before}° before, {after}° after: {a}");
    assert!(a["correlation_after"].as_f64().unwrap() > a["correlation_before"].as_f64().unwrap(), "{a}");
    assert!((lenses[1]["roll"].as_f64().unwrap() - 90.0).abs() < 8.0, "{a}");
}

#[test]
fn a_misaligned_dual_fisheye_is_aligned_in_its_overlap() {
    // Rendered with fov 200° and the second lens turned 1.2° in yaw, −0.8° in pitch and 0.6° in
    // roll off its nominal 180°; calibrate starts from SPEC's layout (190°, exactly 180°).
    let c = cases::DualCase::new("fov 200, turned", 200.0, [1.2, -0.8, 0.6]);
    let (cal, e) = cases::run_dual(&c, true, false);
    assert!(e.fov[0].abs() < 0.3, "fov off by {:.3}° (σ {:.3})", e.fov[0], e.fov_sigma[0]);
    for k in 0..3 {
        assert!(e.turn[k].abs() < 0.1, "turn {k} off by {:.3}° (σ {:.3})", e.turn[k], e.turn_sigma[k]);
        assert!(e.turn_sigma[k] > 0.0 && e.turn_sigma[k] < 0.5, "σ {:?}", e.turn_sigma);
    }
    assert!(e.turn_angle < 0.1, "relative orientation off by {:.3}°", e.turn_angle);
    // Before, the same detail is seen pixels apart; after, the clear matches agree.
    assert!(e.before_px > 5.0, "before {:.2} px", e.before_px);
    if e.after_px.is_finite() {
        assert!(e.after_px < e.before_px / 4.0, "after {:.2} px, before {:.2}", e.after_px, e.before_px);
    }
    // The camera block carries the fitted layout.
    let spec = cal.spec();
    let Some(LensField::Lenses(l)) = &spec.lens else { panic!("no lenses in {spec:?}") };
    assert!((l[1].yaw.unwrap() - 181.2).abs() < 0.1 && (l[0].fov.unwrap() - 200.0).abs() < 0.3, "{l:?}");
}

#[test]
fn a_dual_fisheye_relative_roll_is_searched_all_round() {
    // No --lens-roll: lens 0 keeps roll 0 (which way is up is not in the overlap), and lens 1's
    // roll relative to it is found; here the frame's layout differs from 0/0 by 180°.
    let c = cases::DualCase {
        roll: [-90.0, -90.0],
        ..cases::DualCase::new("fov 196, rolls −90/−90", 196.0, [0.0, 0.7, 0.0])
    };
    let (cal, e) = cases::run_dual(&c, false, false);
    assert!(e.fov[0].abs() < 0.3, "fov off by {:.3}°", e.fov[0]);
    assert!(e.turn_angle < 0.15, "relative orientation off by {:.3}°: {:?}", e.turn_angle, cal.alignment);
}

/// A dual fisheye in the Theta S live layout (lenses rolled −90°/90°) calibrated without
/// `--lens-roll` comes out turned by 90° (lens 0 keeps roll 0); verticals clicked bottom
/// first level it: the block then shows every world point where the true camera does. The
/// same verticals refused by `measure`'s 60° check before (a tilt of 90°).
#[test]
fn verticals_level_a_dual_fisheye_turned_by_90_degrees() {
    use flat360::geometry::Vec3;
    let c = cases::DualCase::new("Theta live layout", 196.0, [0.0, 0.0, 0.0]);
    let truth = c.spec().build(c.size[0], c.size[1]).unwrap();
    let scene = cases::scene();
    let (hw, hd) = (scene.room_width / 2.0, scene.room_depth / 2.0);
    let mut verticals = Vec::new();
    for (x, z) in [(hw, hd), (-hw, hd), (hw, -hd), (-hw, -hd)] {
        let (a, b) = (scene.pixel_of(&truth, Vec3::new(x, 0.0, z)), scene.pixel_of(&truth, Vec3::new(x, 150.0, z)));
        let (a, b) = (a.unwrap(), b.unwrap());
        verticals.push((flat360::measure::Click { u: a[0], v: a[1] }, flat360::measure::Click { u: b[0], v: b[1] }));
    }
    let img = c.render();
    let opts = Options { projection: ProjectionKind::DualFisheye, verticals: verticals.clone(), ..Options::default() };
    let cal = calibrate(&Brightness::of_plane(&img), &opts).expect("calibrates");
    let t = cal.tilt.expect("levelled");
    assert!((t.tilt - 90.0).abs() < 3.0, "the layout found is turned by {:.2}° ± {:.2}", t.tilt, t.tilt_sigma);
    assert!(t.tilt_sigma > 0.0 && t.tilt_sigma < 3.0, "tilt sigma {:.3}", t.tilt_sigma);
    let found = cal.spec().build(c.size[0], c.size[1]).unwrap();
    let mut worst = 0.0f64;
    for p in [
        Vec3::new(hw, 200.0, 0.0),
        Vec3::new(0.0, 50.0, -hd),
        Vec3::new(-hw, 120.0, hd * 0.5),
        Vec3::new(0.0, 0.0, 0.0),
    ] {
        let (a, b) = (scene.pixel_of(&truth, p).unwrap(), scene.pixel_of(&found, p).unwrap());
        worst = worst.max((a[0] - b[0]).hypot(a[1] - b[1]));
    }
    assert!(worst < 4.0, "world points off by up to {worst:.2} px after levelling: {t:?}");
    // Clicked the other way round (top first), the verticals say the camera is upside down
    // about another axis: not where the truth is.
    let flipped: Vec<_> = verticals.iter().map(|(a, b)| (*b, *a)).collect();
    let opts = Options { projection: ProjectionKind::DualFisheye, verticals: flipped, ..Options::default() };
    let wrong =
        calibrate(&Brightness::of_plane(&img), &opts).expect("calibrates").spec().build(c.size[0], c.size[1]).unwrap();
    let p = Vec3::new(hw, 200.0, 0.0);
    let (a, b) = (scene.pixel_of(&truth, p).unwrap(), scene.pixel_of(&wrong, p).unwrap());
    assert!((a[0] - b[0]).hypot(a[1] - b[1]) > 20.0, "the click order decides which way is up");
}

#[test]
fn the_circles_one_sigma_covers_the_rim_bias() {
    // Random circles (cut off, tilted, dark, noisy, JPEG, burnt-in text, fov 180° whose rim
    // sees the walls): the truth within 2σ in most trials, and the sigma not inflated to
    // make it so (the errors are hundredths of a pixel).
    let n = 24;
    let trials: Vec<cases::CircleTrial> =
        (0..n).map(|i| cases::run_circle(&cases::circle_trial(1000 + i, true)).expect("found")).collect();
    for k in 0..3 {
        let inside = trials.iter().filter(|t| t.error[k].abs() <= 2.0 * t.sigma[k]).count();
        let mut s: Vec<f64> = trials.iter().map(|t| t.sigma[k]).collect();
        s.sort_by(f64::total_cmp);
        let what = ["centre x", "centre y", "radius"][k];
        assert!(inside * 10 >= n as usize * 8, "{what}: truth within 2σ in only {inside} of {n}: {trials:?}");
        assert!(s[s.len() / 2] < 0.15, "{what}: median σ {:.3} px", s[s.len() / 2]);
    }
}
