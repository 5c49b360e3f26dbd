//! `flat360 calibrate` without `--line`: lines straight in the world found in the frame
//! (`calibrate::lines`) give the fov and the lens model — on rendered frames within 1° of the
//! truth and the right model; a frame without lines says so in one line and still reports the
//! circle; the real ceiling fisheye gives a plausible fov.

#[path = "common/calibration_cases.rs"]
mod cases;
mod common;

use cases::{run, Case, Rng};
use common::{run_ok, shared_data, tempdir};
use flat360::config::{LensKind, OutputFormat};
use flat360::media::still;
use flat360::remap::Plane;

fn auto(c: Case) {
    let c = Case { auto_lines: true, ..c };
    let (cal, e) = run(&c, true, false);
    let a = cal.auto_lines.as_ref().expect("the search ran");
    assert!(a.failure.is_none(), "{}: {:?}", c.name, a.failure);
    assert!(a.used >= 10, "{}: only {} lines used of {} candidates", c.name, a.used, a.candidates);
    assert_eq!(cal.lines.len(), a.used, "{}: the lines used are the calibration's lines", c.name);
    assert!(e.fov_deg.abs() < 1.0, "{}: fov off by {:+.2}° (σ {:.2})", c.name, e.fov_deg, e.fov_sigma);
    assert_eq!(e.lens_found, c.lens, "{}: lens model", c.name);
    assert!(e.lens_distinguished, "{}: the lines should tell the models apart", c.name);
    // The sigma is honest: the truth within 3 σ.
    assert!(e.fov_deg.abs() < 3.0 * e.fov_sigma, "{}: fov {:+.2}° σ {:.2}", c.name, e.fov_deg, e.fov_sigma);
}

#[test]
fn lines_found_in_a_rendered_equisolid_frame_give_its_fov_and_model() {
    auto(Case::new("equisolid 200", LensKind::Equisolid, 200.0));
}

#[test]
fn lines_found_under_noise_and_jpeg_tell_a_stereographic_lens() {
    auto(Case { jpeg: Some(50), ..Case::new("stereographic 170, JPEG q50", LensKind::Stereographic, 170.0) });
}

#[test]
fn lines_found_at_the_rim_of_a_220_degree_lens_do_not_outvote_the_right_model() {
    // With a loose consensus the rim's lines, a little bent by a stereographic lens of 197°,
    // made that the answer (−23° off, σ 0.34°).
    auto(Case::new("equidistant 220", LensKind::Equidistant, 220.0));
}

fn json(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

/// A lit disc of noise on black: an image circle and no line at all.
fn textureless(path: &std::path::Path) {
    let (w, h) = (640u32, 480u32);
    let mut rng = Rng(0xD15C);
    let mut data = vec![0u8; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let r = (x as f64 + 0.5 - 321.5).hypot(y as f64 + 0.5 - 238.2);
            if r < 220.0 {
                data[(y * w + x) as usize] = (150.0 + 6.0 * rng.gauss()).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    let img = Plane { width: w, height: h, channels: 1, data: data.into() };
    std::fs::write(path, still::encode(&img, OutputFormat::Png, 90).unwrap()).unwrap();
}

#[test]
fn a_frame_without_lines_says_so_in_one_line_and_keeps_the_circle() {
    let dir = tempdir();
    let f = dir.path().join("disc.png");
    textureless(&f);
    let f = f.to_str().unwrap();
    let out = run_ok(&["calibrate", f]);
    let text = String::from_utf8_lossy(&out.stdout);
    let said: Vec<&str> = text.lines().filter(|l| l.contains("not found automatically")).collect();
    assert_eq!(said.len(), 1, "one line says the lines were not found: {text}");
    assert!(said[0].contains("not measured") && said[0].contains("--line U,V:U,V"), "{}", said[0]);
    assert!(text.contains("image circle (found)"), "the circle is still reported: {text}");
    let j = json(&run_ok(&["calibrate", f, "--json"]));
    assert_eq!(j["fov_measured"], false, "{j}");
    assert_eq!(j["fov_sigma"], serde_json::Value::Null, "{j}");
    assert_eq!(j["lines_used"], 0, "{j}");
    assert_eq!(j["lines_source"], serde_json::Value::Null, "{j}");
    assert!(j["auto_lines"]["failure"].as_str().is_some_and(|s| s.contains("--line")), "{j}");
    assert!((j["radius"].as_f64().unwrap() - 220.0).abs() < 1.5, "{j}");
    // --no-auto-lines: no search at all.
    let j = json(&run_ok(&["calibrate", f, "--json", "--no-auto-lines"]));
    assert_eq!(j["auto_lines"], serde_json::Value::Null, "{j}");
    assert_eq!(j["fov_measured"], false, "{j}");
}

#[test]
fn the_command_uses_the_lines_it_found_and_draws_them() {
    let dir = tempdir();
    let d = |n: &str| dir.path().join(n).to_string_lossy().to_string();
    run_ok(&["synth", "-o", &d("f.png"), "--projection", "fisheye", "--size", "800x600"]);
    let j = json(&run_ok(&["calibrate", &d("f.png"), "--json", "--annotate", &d("a.png")]));
    assert_eq!(j["lines_source"], "automatic", "{j}");
    assert!(j["lines_used"].as_u64().unwrap() >= 5, "{j}");
    assert!(j["lines_auto"].as_u64().unwrap() >= j["lines_used"].as_u64().unwrap(), "{j}");
    assert_eq!(j["fov_measured"], true, "{j}");
    // synth's default fisheye: 180° equidistant.
    assert!((j["fov"].as_f64().unwrap() - 180.0).abs() < 1.0, "{j}");
    assert_eq!(j["lens"], "equidistant", "{j}");
    // The found lines' points are drawn orange.
    let pic = common::read(std::path::Path::new(&d("a.png")));
    let orange = (0..pic.height)
        .flat_map(|y| (0..pic.width).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let p = pic.pixel(x, y);
            p[0] > 230 && (130..=170).contains(&p[1]) && p[2] < 30
        })
        .count();
    assert!(orange > 200, "only {orange} orange pixels");
}

#[test]
fn the_real_ceiling_fisheye_gives_a_plausible_fov_from_its_own_lines() {
    let Some(p) = shared_data("ceiling_fisheye_lunch.jpg") else { return };
    let j = json(&run_ok(&["calibrate", p.to_str().unwrap(), "--json"]));
    assert_eq!(j["lines_source"], "automatic", "{j}");
    assert!(j["lines_used"].as_u64().unwrap() >= 5, "{j}");
    // A ceiling fisheye whose circle fills its 2048² frame, walls seen up to the rim: 175–200°
    // (found 185 ± 2°; clicked lines and the lens's data sheet are not available).
    let fov = j["fov"].as_f64().unwrap();
    assert!((175.0..=200.0).contains(&fov), "{j}");
    let s = j["fov_sigma"].as_f64().unwrap();
    assert!(s > 0.0 && s < 5.0, "{j}");
}
