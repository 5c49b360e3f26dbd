//! End-to-end tests of the real binary: `flatten` and `synth` as a user runs them, and every
//! kind of bad input rejected with one clear line and a non-zero exit, never a panic.

mod common;

use common::{read, run, run_ok, tempdir};
use std::path::{Path, PathBuf};

fn fails_cleanly(args: &[&str], expect: &str) {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "flat360 {args:?} should fail");
    assert!(!err.contains("panicked"), "flat360 {args:?} panicked: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "flat360 {args:?}: expected one line, got {err:?}");
    assert!(lines[0].contains(expect), "flat360 {args:?}: {:?} does not mention {expect:?}", lines[0]);
}

fn sample(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let p = dir.join(name);
    let mut a = vec!["synth", "-o", p.to_str().unwrap(), "--supersample", "1"];
    a.extend_from_slice(extra);
    run_ok(&a);
    p
}

fn bad(name: &str) -> String {
    format!("{}/tests/bad/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn bad_files_are_rejected_with_one_line() {
    let dir = tempdir();
    let out = dir.path().join("o.png");
    let o = out.to_str().unwrap();
    fails_cleanly(&["flatten", "/no/such/file.jpg", "-o", o], "/no/such/file.jpg");
    fails_cleanly(&["flatten", &bad("empty.png"), "-o", o], "empty file");
    fails_cleanly(&["flatten", &bad("not-an-image.jpg"), "-o", o], "not a JPEG, PNG or TIFF");
    fails_cleanly(&["flatten", &bad("truncated.png"), "-o", o], "truncated.png");
    fails_cleanly(&["flatten", &bad("truncated.jpg"), "-o", o], "truncated JPEG");
    assert!(!out.exists(), "no output may be written for a bad input");
}

#[test]
fn bad_parameters_are_rejected_with_one_line_naming_field_and_value() {
    let dir = tempdir();
    let eq = sample(dir.path(), "eq.png", &["--size", "256x128"]);
    let fe = sample(dir.path(), "fe.png", &["--size", "256x256", "--projection", "fisheye"]);
    let (eq, fe) = (eq.to_str().unwrap(), fe.to_str().unwrap());
    let o = dir.path().join("o.png");
    let o = o.to_str().unwrap();
    let fisheye = |extra: &[&'static str]| {
        let mut a = vec!["flatten", fe, "-o", o, "--projection", "fisheye"];
        a.extend_from_slice(extra);
        a
    };
    fails_cleanly(&["flatten", eq, "-o", o, "--size", "0x100"], "size = 0x100");
    fails_cleanly(&["flatten", eq, "-o", o, "--size", "100000x100000"], "size = 100000x100000");
    fails_cleanly(&["flatten", eq, "-o", o, "--size", "big"], "WIDTHxHEIGHT");
    fails_cleanly(&["flatten", eq, "-o", o, "--hfov", "180"], "hfov = 180");
    fails_cleanly(&["flatten", eq, "-o", o, "--hfov", "0"], "hfov = 0");
    fails_cleanly(&["flatten", eq, "-o", o, "--hfov", "-20"], "hfov = -20");
    fails_cleanly(&["flatten", eq, "-o", o, "--view", "cylindrical", "--hfov", "400"], "hfov = 400");
    fails_cleanly(&["flatten", eq, "-o", o, "--azimuth", "NaN"], "azimuth = NaN");
    fails_cleanly(&["flatten", eq, "-o", o, "--elevation", "inf"], "elevation = inf");
    fails_cleanly(&["flatten", eq, "-o", o, "--camera-pitch", "nan"], "camera_pitch = NaN");
    fails_cleanly(&["flatten", eq, "-o", o, "--projection", "sphere"], "'sphere' for '--projection");
    fails_cleanly(&["flatten", eq, "-o", o, "--view", "tiny-planet"], "'tiny-planet' for '--view");
    fails_cleanly(&["flatten", eq, "-o", o, "--interp", "cubic-spline"], "'cubic-spline' for '--interp");
    fails_cleanly(&["flatten", eq, "-o", o, "--antialias", "maybe"], "'maybe' for '--antialias");
    fails_cleanly(&["flatten", eq, "-o", o, "--fov", "180"], "fov = given");
    fails_cleanly(&fisheye(&["--lens", "fishy"]), "'fishy' for '--lens");
    fails_cleanly(&fisheye(&["--fov", "0"]), "fov = 0");
    fails_cleanly(&fisheye(&["--fov", "400"]), "fov = 400");
    fails_cleanly(&fisheye(&["--lens", "orthographic", "--fov", "200"]), "fov = 200");
    fails_cleanly(&fisheye(&["--center", "5000,5000"]), "center = 5000,5000");
    fails_cleanly(&fisheye(&["--radius", "0"]), "radius = 0");
    fails_cleanly(&fisheye(&["--mount", "sideways"]), "'sideways' for '--mount");
    fails_cleanly(&fisheye(&["--kb", "0.1,0,0,0"]), "kannala-brandt");
    fails_cleanly(&["flatten", eq, "-o", "/no/such/dir/out.png"], "does not exist");
    fails_cleanly(&["flatten", eq, "-o", &o.replace(".png", ".xyz")], "unknown output extension");
    fails_cleanly(&["flatten", eq], "--output");
    fails_cleanly(&["flatten", eq, "-o", o, "--quality", "0"], "--quality = 0");
    fails_cleanly(&["flatten", eq, "-o", o, "--no-such-option"], "--no-such-option");
    fails_cleanly(&["synth", "-o", o, "--camera-height", "-5"], "--camera-height = -5");
    fails_cleanly(&["synth", "-o", o, "--size", "0x0"], "image size = 0x0");
}

#[test]
fn bad_configurations_name_the_file_field_and_value() {
    let dir = tempdir();
    let eq = sample(dir.path(), "eq.png", &["--size", "256x128"]);
    let eq = eq.to_str().unwrap();
    let out = dir.path().join("views");
    let cfg = dir.path().join("cameras.toml");
    let check = |text: &str, expect: &str| {
        std::fs::write(&cfg, text).unwrap();
        fails_cleanly(
            &["flatten", eq, "--config", cfg.to_str().unwrap(), "--camera", "c", "--out", out.to_str().unwrap()],
            expect,
        );
    };
    check("[[camera]\nname = \"c\"", "cameras.toml: line 1");
    check("[[camera]]\nname = \"c\"\nprojektion = \"fisheye\"", "unknown field `projektion`");
    check(
        "[[camera]]\nname = \"c\"\nprojection = \"fisheye\"\nfov = -3\n[[camera.view]]\nname = \"v\"",
        "camera 'c': fov = -3",
    );
    check(
        "[[camera]]\nname = \"c\"\n[[camera.view]]\nname = \"door\"\nhfov = 190.0",
        "camera 'c': view 'door': hfov = 190",
    );
    check("[[camera]]\nname = \"c\"\n[[camera.view]]\nname = \"v\"\nsize = [0, 10]", "size = 0x10");
    check("[[camera]]\nname = \"other\"\n[[camera.view]]\nname = \"v\"", "--camera = c: not in");
    check("[[camera]]\nname = \"c\"\n[[camera]]\nname = \"c\"", "used by another camera");
    check("[[camera]]\nname = \"c\"\n[[camera.view]]\nname = \"../x\"", "name = \"../x\"");
    check("[[camera]]\nname = \"c\"", "has no [[camera.view]]");
    fails_cleanly(&["flatten", eq, "--config", "/no/such.toml", "--camera", "c", "--out", "x"], "/no/such.toml");
}

#[test]
fn flatten_writes_jpeg_png_and_tiff_and_output_does_not_depend_on_threads() {
    let dir = tempdir();
    let eq = sample(dir.path(), "eq.png", &["--size", "1024x512"]);
    let eq = eq.to_str().unwrap();
    let mut outputs = Vec::new();
    for threads in ["1", "2"] {
        let o = dir.path().join(format!("t{threads}.png"));
        run_ok(&[
            "--threads",
            threads,
            "flatten",
            eq,
            "-o",
            o.to_str().unwrap(),
            "--azimuth",
            "-150",
            "--size",
            "400x300",
            "--no-cache",
        ]);
        outputs.push(std::fs::read(&o).unwrap());
    }
    assert!(outputs[0] == outputs[1], "PNG bytes differ between 1 and 2 threads");
    for ext in ["jpg", "tif"] {
        let o = dir.path().join(format!("v.{ext}"));
        run_ok(&["flatten", eq, "-o", o.to_str().unwrap(), "--size", "64x48"]);
        let img = read(&o);
        assert_eq!((img.width, img.height), (64, 48));
    }
}

#[test]
fn flatten_with_a_config_writes_every_view_of_the_camera() {
    let dir = tempdir();
    let fe = sample(dir.path(), "fe.png", &["--size", "512x512", "--projection", "fisheye", "--camera-height", "280"]);
    let cfg = dir.path().join("cameras.toml");
    std::fs::write(
        &cfg,
        r#"
[daemon]
cache_dir = "CACHE"
[[camera]]
name = "lobby"
source = { watch = "/srv/recorder/lobby", pattern = "*.mp4" }
projection = "fisheye"
lens = "equidistant"
fov = 180
mount = "ceiling"
[[camera.view]]
name = "door"
azimuth = 45.0
elevation = -30.0
size = [320, 180]
[[camera.view]]
name = "desk"
azimuth = 200.0
elevation = -40.0
size = [200, 150]
output = "jpeg"
[[camera.view]]
name = "ring"
type = "cylindrical"
elevation = -30.0
size = [720, 160]
"#
        .replace("CACHE", dir.path().join("cache").to_str().unwrap()),
    )
    .unwrap();
    let out = dir.path().join("views");
    run_ok(&[
        "flatten",
        fe.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--camera",
        "lobby",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!((read(&out.join("door.png")).width, read(&out.join("door.png")).height), (320, 180));
    assert_eq!(read(&out.join("desk.jpg")).width, 200);
    assert_eq!(read(&out.join("ring.png")).width, 720);
    // The configured cache folder received one table per view.
    assert_eq!(std::fs::read_dir(dir.path().join("cache")).unwrap().count(), 3);
    // Command-line view options cannot be mixed with a configured camera.
    fails_cleanly(
        &[
            "flatten",
            fe.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--camera",
            "lobby",
            "--out",
            out.to_str().unwrap(),
            "--hfov",
            "60",
        ],
        "drop them",
    );
}

#[test]
fn the_thesis_two_step_method_is_reproduced() {
    // Step 1: sphere → cylinder at the input's width; step 2: cylinder → cylinder-flat.
    // Going through the cylinder image must give the same view as going directly.
    let dir = tempdir();
    let eq = sample(dir.path(), "eq.png", &["--size", "2048x1024"]);
    let cyl = dir.path().join("cyl.png");
    run_ok(&[
        "flatten",
        eq.to_str().unwrap(),
        "-o",
        cyl.to_str().unwrap(),
        "--view",
        "cylindrical",
        "--hfov",
        "360",
        "--size",
        "2048x1024",
    ]);
    let c = read(&cyl);
    assert_eq!((c.width, c.height), (2048, 1024));
    // Columns keep their azimuth: the cylinder's centre row equals the panorama's horizon row.
    let e = read(&eq);
    let row = |p: &flat360::remap::Plane, y: u32| {
        p.data[(y * p.width * 3) as usize..((y + 1) * p.width * 3) as usize].to_vec()
    };
    let diff: f64 =
        row(&c, 512).iter().zip(row(&e, 512)).map(|(a, b)| (*a as f64 - b as f64).abs()).sum::<f64>() / (2048.0 * 3.0);
    assert!(diff < 1.0, "horizon rows differ by {diff} on average");

    let two_step = dir.path().join("two.png");
    run_ok(&[
        "flatten",
        cyl.to_str().unwrap(),
        "-o",
        two_step.to_str().unwrap(),
        "--projection",
        "cylindrical",
        "--view",
        "cylinder-flat",
        "--azimuth",
        "-60",
        "--hfov",
        "100",
        "--size",
        "400x500",
    ]);
    let direct = dir.path().join("direct.png");
    run_ok(&[
        "flatten",
        eq.to_str().unwrap(),
        "-o",
        direct.to_str().unwrap(),
        "--view",
        "cylinder-flat",
        "--azimuth",
        "-60",
        "--hfov",
        "100",
        "--size",
        "400x500",
    ]);
    let p = common::psnr(&read(&two_step), &read(&direct));
    eprintln!("thesis two-step vs direct: PSNR {p:.1} dB");
    assert!(p > 30.0, "two-step and direct cylinder-flat views differ: {p:.1} dB");
}

#[test]
fn synth_writes_landmarks_that_match_the_image_geometry() {
    let dir = tempdir();
    let img = dir.path().join("s.png");
    let json = dir.path().join("s.json");
    run_ok(&[
        "synth",
        "-o",
        img.to_str().unwrap(),
        "--size",
        "1024x512",
        "--pole",
        "0,300,180",
        "--tripod-spacing",
        "60",
        "--scene-json",
        json.to_str().unwrap(),
    ]);
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let marks = doc["landmarks"].as_array().unwrap();
    assert_eq!(marks.len(), 5);
    // The pole straight ahead: its foot and top lie on the centre column, the foot below the
    // horizon by atan(150/300), the top above it by atan(30/300).
    let foot = &marks[0]["pixel"];
    let top = &marks[1]["pixel"];
    assert!((foot[0].as_f64().unwrap() - 512.0).abs() < 1e-9);
    let v = |a: f64| 256.0 - a.to_degrees() / 180.0 * 512.0;
    assert!((foot[1].as_f64().unwrap() - v(-(150.0f64 / 300.0).atan())).abs() < 1e-9);
    assert!((top[1].as_f64().unwrap() - v((30.0f64 / 300.0).atan())).abs() < 1e-9);
    assert!((doc["tripod_foot_distance"].as_f64().unwrap() - 60.0 / 3f64.sqrt()).abs() < 1e-9);
}
