//! Height measurement on rendered scenes with known geometry (SPEC §4, issue acceptance):
//! exact clicks within 0.1 %, whole-pixel clicks within 1 % (mean under 0.5 %), the reference
//! object agreeing with the camera height, an honest sigma, and the tilt correction.

mod common;

use common::scenes::*;
use common::tempdir;
use flat360::config::{CameraSpec, LensField, LensKind, ProjectionKind};
use flat360::geometry::Vec3;
use flat360::measure::{measure, measure_with_model, Click, Reference, Request, Source};
use flat360::synth::Pole;

fn rel_err(est: f64, truth: f64) -> f64 {
    (est - truth).abs() / truth
}

fn situations() -> Vec<Situation> {
    let mut all = Vec::new();
    for h in THESIS_HEIGHTS {
        for d in THESIS_DEPTHS {
            for o in THESIS_OFFSETS {
                all.push(thesis(h, d, o));
            }
        }
    }
    for hc in [250.0, 275.0, 300.0] {
        for dist in [80.0, 150.0, 250.0, 350.0] {
            for az in [0.0, 75.0, 160.0, 250.0] {
                all.push(ceiling(hc, dist, az, 175.0));
            }
        }
    }
    all
}

#[test]
fn exact_clicks_give_the_true_height_within_a_tenth_of_a_percent() {
    let mut rng = Rng(1);
    for s in situations() {
        let m = measure(&s.camera, &by_camera_height(&s, Clicking::Exact, 1.0, &mut rng)).unwrap();
        assert!(rel_err(m.height, s.subject.height) < 1e-3, "{} vs {}", m.height, s.subject.height);
        assert!(rel_err(m.camera_height, s.scene.camera.y) < 1e-9);
        if s.scene.tripod_spacing.is_some() {
            let m = measure(&s.camera, &by_tripod(&s, Clicking::Exact, 1.0, &mut rng)).unwrap();
            assert!(rel_err(m.height, s.subject.height) < 1e-3, "tripod: {} vs {}", m.height, s.subject.height);
            assert!(rel_err(m.camera_height, s.scene.camera.y) < 1e-6, "tripod camera height {}", m.camera_height);
        }
    }
}

#[test]
fn whole_pixel_clicks_stay_within_one_percent_on_equirect_and_ceiling_fisheye() {
    let mut rng = Rng(2);
    for (label, filter) in [("equirect", true), ("ceiling fisheye", false)] {
        let mut errs = Vec::new();
        for s in situations().into_iter().filter(|s| s.scene.tripod_spacing.is_some() == filter) {
            let req = if filter {
                by_tripod(&s, Clicking::WholePixel, 0.29, &mut rng)
            } else {
                by_camera_height(&s, Clicking::WholePixel, 0.29, &mut rng)
            };
            let m = measure(&s.camera, &req).unwrap();
            errs.push(rel_err(m.height, s.subject.height));
        }
        let worst = errs.iter().cloned().fold(0.0, f64::max);
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        eprintln!(
            "{label}: whole-pixel clicks, {} scenes: mean error {:.3} %, worst {:.3} %",
            errs.len(),
            mean * 100.0,
            worst * 100.0
        );
        assert!(worst < 0.01, "{label}: worst {worst}");
        assert!(mean < 0.005, "{label}: mean {mean}");
    }
}

#[test]
fn the_reference_object_method_agrees_with_the_camera_height_method() {
    let mut rng = Rng(3);
    for (hc, dist) in [(150.0, 200.0), (280.0, 150.0), (120.0, 90.0)] {
        let mut s = thesis(hc, dist, 40.0);
        let reference = Pole { x: -120.0, z: 250.0, height: 200.0, radius: 3.0 };
        s.scene.poles.push(reference);
        let req = by_camera_height(&s, Clicking::WholePixel, 0.5, &mut rng);
        let by_height = measure(&s.camera, &req).unwrap();
        let base = click(&s, Vec3::new(reference.x, 0.0, reference.z), Clicking::WholePixel, &mut rng);
        let top = click(&s, Vec3::new(reference.x, reference.height, reference.z), Clicking::WholePixel, &mut rng);
        let by_object = measure(
            &s.camera,
            &Request { reference: Reference::Object { base, top, height: 200.0, sigma: 0.0 }, ..req.clone() },
        )
        .unwrap();
        assert!(
            (by_object.camera_height - hc).abs() / hc < 0.005,
            "camera height from the object: {}",
            by_object.camera_height
        );
        let diff = (by_object.height - by_height.height).abs();
        let sigma = (by_object.height_sigma.powi(2) + by_height.height_sigma.powi(2)).sqrt();
        assert!(
            diff < 3.0 * sigma.max(0.1) && diff / 180.0 < 0.01,
            "object {} vs camera height {}",
            by_object.height,
            by_height.height
        );
    }
}

#[test]
fn the_reported_sigma_is_honest_under_jittered_clicks() {
    // Over many jittered repetitions the truth lies within two reported sigmas ≈ 95 % of the
    // time, for both references and both camera kinds.
    let mut rng = Rng(4);
    let sigma = 1.5;
    let cases = [
        thesis(150.0, 60.0, 30.0),
        thesis(120.0, 120.0, -60.0),
        ceiling(275.0, 150.0, 40.0, 175.0),
        ceiling(300.0, 300.0, 200.0, 160.0),
    ];
    let mut inside = 0;
    let mut total = 0;
    for s in &cases {
        for k in 0..400 {
            let req = if s.scene.tripod_spacing.is_some() && k % 2 == 0 {
                by_tripod(s, Clicking::Jitter(sigma), sigma, &mut rng)
            } else {
                by_camera_height(s, Clicking::Jitter(sigma), sigma, &mut rng)
            };
            let m = measure(&s.camera, &req).unwrap();
            total += 1;
            if (m.height - s.subject.height).abs() <= 2.0 * m.height_sigma {
                inside += 1;
            }
        }
    }
    let coverage = inside as f64 / total as f64;
    eprintln!("jittered clicks (σ = {sigma} px): truth within 2σ in {:.1} % of {total}", coverage * 100.0);
    assert!((0.92..=0.98).contains(&coverage), "coverage {coverage}");
}

#[test]
fn the_total_sigma_is_honest_when_every_input_is_jittered() {
    // Clicks, image circle, field of view, tilt and the reference length are all drawn from
    // their stated uncertainties around the truth; the truth must lie within the reported
    // two sigmas in 90–99 % of the trials, and no single source may be left out.
    let mut rng = Rng(6);
    let fisheye = |hc: f64, dist: f64, az: f64, h: f64| {
        let (s, truth) = tilted_ceiling(hc, dist, az, h);
        (s, truth, [2048u32, 2048])
    };
    let equirect = |hc: f64, depth: f64, off: f64| {
        let truth = CameraSpec { camera_pitch: Some(0.0), camera_roll: Some(0.0), ..CameraSpec::default() };
        let mut s = thesis(hc, depth, off);
        s.camera = truth.build(5376, 2688).unwrap();
        (s, truth, [5376u32, 2688])
    };
    let fish_sigmas = Sigmas { click: 1.0, center: 2.0, radius: 3.0, fov: 1.5, tilt: 0.5, reference: 3.0 };
    let equi_sigmas = Sigmas { click: 1.0, center: 0.0, radius: 0.0, fov: 0.0, tilt: 0.3, reference: 0.5 };
    let cases = [
        (fisheye(275.0, 150.0, 40.0, 175.0), &fish_sigmas),
        (fisheye(300.0, 300.0, 200.0, 160.0), &fish_sigmas),
        (fisheye(250.0, 80.0, 300.0, 180.0), &fish_sigmas),
        (equirect(150.0, 90.0, 30.0), &equi_sigmas),
        (equirect(120.0, 120.0, -60.0), &equi_sigmas),
    ];
    let (mut in1, mut in2, mut total, mut clicks_only) = (0, 0, 0, 0);
    let mut dominant = std::collections::BTreeMap::new();
    for ((s, truth, [w, h]), sg) in &cases {
        for _ in 0..300 {
            let spec = believed(truth, sg, &mut rng);
            let req = jittered_request(s, sg, &mut rng);
            let m = measure_with_model(&spec, *w, *h, &req).unwrap();
            let c = m.contributions;
            let sum = c.clicks.powi(2) + c.circle.powi(2) + c.lens.powi(2) + c.tilt.powi(2) + c.reference.powi(2);
            assert!(
                (sum.sqrt() - m.height_sigma).abs() < 1e-9 * m.height_sigma.max(1.0),
                "{c:?} vs {}",
                m.height_sigma
            );
            assert!(c.clicks > 0.0 && c.reference > 0.0 && c.tilt >= 0.0);
            if truth.projection == Some(ProjectionKind::Fisheye) {
                assert!(c.circle > 0.0 && c.lens > 0.0, "{c:?}");
            }
            *dominant.entry(format!("{:?}", m.dominant.unwrap())).or_insert(0) += 1;
            let err = (m.height - s.subject.height).abs();
            total += 1;
            in1 += (err <= m.height_sigma) as usize;
            in2 += (err <= 2.0 * m.height_sigma) as usize;
            clicks_only += (err <= 2.0 * c.clicks) as usize;
        }
    }
    let (c1, c2) = (in1 as f64 / total as f64, in2 as f64 / total as f64);
    eprintln!(
        "all inputs jittered: truth within 1σ in {:.1} %, within 2σ in {:.1} % of {total} trials; dominant: {dominant:?}",
        c1 * 100.0,
        c2 * 100.0
    );
    let c0 = clicks_only as f64 / total as f64;
    eprintln!("the clicks' sigma alone would cover the truth within 2σ in {:.1} %", c0 * 100.0);
    assert!((0.90..=0.99).contains(&c2), "2σ coverage {c2}");
    assert!(c0 < 0.85, "the camera model's uncertainty should matter here: {c0}");
    assert!((0.55..=0.80).contains(&c1), "1σ coverage {c1}");
}

#[test]
fn clicks_alone_understate_the_sigma_when_the_lens_is_uncertain() {
    // The same ceiling measurement with and without the camera model's uncertainty: the
    // clicks-only sigma is the click contribution of the full one, and the lens dominates a
    // far subject.
    let mut rng = Rng(7);
    let s = ceiling(275.0, 300.0, 40.0, 175.0);
    let req = by_camera_height(&s, Clicking::Exact, 1.0, &mut rng);
    let spec = CameraSpec {
        projection: Some(ProjectionKind::Fisheye),
        lens: Some(LensField::Model(LensKind::Equidistant)),
        fov: Some(180.0),
        fov_sigma: Some(2.0),
        center_sigma: Some([1.0, 1.0]),
        radius_sigma: Some(2.0),
        camera_pitch_sigma: Some(0.5),
        camera_roll_sigma: Some(0.5),
        ..CameraSpec::default()
    };
    let clicks_only = measure(&s.camera, &req).unwrap();
    let full = measure_with_model(&spec, 2048, 2048, &req).unwrap();
    assert!((full.height - clicks_only.height).abs() < 1e-9);
    assert!((full.contributions.clicks - clicks_only.height_sigma).abs() < 1e-9);
    assert!(
        full.height_sigma > 2.0 * clicks_only.height_sigma,
        "{} vs {}",
        full.height_sigma,
        clicks_only.height_sigma
    );
    assert_eq!(full.dominant, Some(Source::Lens), "{:?}", full.contributions);
    eprintln!("ceiling 275 cm, subject 300 cm away: {:?}, total ±{:.2}", full.contributions, full.height_sigma);
}

#[test]
fn two_verticals_correct_a_three_degree_tilt_to_within_one_percent() {
    let mut rng = Rng(5);
    for (pitch, roll) in [(3.0, 0.0), (0.0, 3.0), (-2.1, 2.1)] {
        // The camera truly is tilted; the examiner's model of it is level.
        let mut s = thesis(150.0, 90.0, 20.0);
        let level = s.camera;
        s.camera = CameraSpec { camera_pitch: Some(pitch), camera_roll: Some(roll), ..CameraSpec::default() }
            .build(5376, 2688)
            .unwrap();
        let studs = [
            Pole { x: -150.0, z: 200.0, height: 250.0, radius: 3.0 },
            Pole { x: 180.0, z: 120.0, height: 250.0, radius: 3.0 },
        ];
        let verticals: Vec<(Click, Click)> = studs
            .iter()
            .map(|p| {
                (
                    click(&s, Vec3::new(p.x, 20.0, p.z), Clicking::WholePixel, &mut rng),
                    click(&s, Vec3::new(p.x, 230.0, p.z), Clicking::WholePixel, &mut rng),
                )
            })
            .collect();
        let req = by_camera_height(&s, Clicking::WholePixel, 0.5, &mut rng);
        let naive = measure(&level, &req).unwrap();
        let corrected = measure(&level, &Request { verticals, ..req }).unwrap();
        eprintln!(
            "tilt pitch {pitch} roll {roll}: uncorrected {:.2} cm, corrected {:.2} ± {:.2} cm (estimated tilt {:.2}°)",
            naive.height, corrected.height, corrected.height_sigma, corrected.tilt
        );
        assert!(rel_err(corrected.height, 180.0) < 0.01, "corrected {}", corrected.height);
        assert!((corrected.tilt - (pitch * pitch + roll * roll).sqrt()).abs() < 0.3, "tilt {}", corrected.tilt);
        assert!(rel_err(naive.height, 180.0) > rel_err(corrected.height, 180.0), "the correction must help");
    }
}

fn fails_cleanly(args: &[&str], expect: &str) {
    let out = common::run(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} should fail");
    assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    assert_eq!(err.lines().filter(|l| !l.trim().is_empty()).count(), 1, "{args:?}: {err}");
    assert!(err.contains(expect), "{args:?}: {err:?} does not mention {expect:?}");
}

#[test]
fn measure_on_a_rendered_image_from_the_command_line() {
    let dir = common::tempdir();
    let img = dir.path().join("room.png");
    let json = dir.path().join("room.json");
    common::run_ok(&[
        "synth",
        "-o",
        img.to_str().unwrap(),
        "--size",
        "2688x1344",
        "--supersample",
        "1",
        "--camera-height",
        "150",
        "--pole",
        "40,150,180,3",
        "--tripod-spacing",
        "60",
        "--tripod-azimuth",
        "150",
        "--scene-json",
        json.to_str().unwrap(),
    ]);
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let px = |k: usize| {
        let p = &doc["landmarks"][k]["pixel"];
        format!("{},{}", p[0].as_f64().unwrap().floor() + 0.5, p[1].as_f64().unwrap().floor() + 0.5)
    };
    let (feet, head, tripod) = (px(0), px(1), px(2));
    let ann = dir.path().join("ann.png");
    let out = common::run_ok(&[
        "measure",
        img.to_str().unwrap(),
        "--feet",
        &feet,
        "--head",
        &head,
        "--tripod-spacing",
        "60",
        "--tripod-foot",
        &tripod,
        "--click-sigma",
        "0.5",
        "--json",
        "--annotate",
        ann.to_str().unwrap(),
    ]);
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["height", "height_sigma", "camera_height", "ground_distance"] {
        assert!(m[k].is_number(), "missing {k}");
    }
    let h = m["height"].as_f64().unwrap();
    assert!((h - 180.0).abs() / 180.0 < 0.01, "height {h}");
    assert!((m["camera_height"].as_f64().unwrap() - 150.0).abs() < 1.5);
    assert!((m["ground_distance"].as_f64().unwrap() - (40f64.hypot(150.0))).abs() < 2.0);
    let pic = common::read(&ann);
    assert_eq!((pic.width, pic.height), (900, 1000));

    // A flattened view of the same image is measured through its view parameters.
    let flat = dir.path().join("flat.png");
    common::run_ok(&[
        "flatten",
        img.to_str().unwrap(),
        "-o",
        flat.to_str().unwrap(),
        "--azimuth",
        "15",
        "--elevation",
        "-20",
        "--hfov",
        "80",
        "--size",
        "1200x1200",
    ]);
    let plan = flat360::config::ViewSpec {
        azimuth: Some(15.0),
        elevation: Some(-20.0),
        hfov: Some(80.0),
        size: Some([1200, 1200]),
        ..Default::default()
    }
    .build(&CameraSpec::default().build(2688, 1344).unwrap(), "v")
    .unwrap();
    let at = |k: usize| {
        let w = &doc["landmarks"][k]["world"];
        let p = Vec3::new(w[0].as_f64().unwrap(), w[1].as_f64().unwrap() - 150.0, w[2].as_f64().unwrap());
        match plan.camera.locate(p.normalized()) {
            flat360::geometry::Hit::One(u, v) => format!("{},{}", u.floor() + 0.5, v.floor() + 0.5),
            other => panic!("landmark not in the flat view: {other:?}"),
        }
    };
    let out = common::run_ok(&[
        "measure",
        flat.to_str().unwrap(),
        "--view",
        "flat",
        "--azimuth",
        "15",
        "--elevation",
        "-20",
        "--hfov",
        "80",
        "--feet",
        &at(0),
        "--head",
        &at(1),
        "--camera-height",
        "150",
        "--json",
    ]);
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let h = m["height"].as_f64().unwrap();
    assert!((h - 180.0).abs() / 180.0 < 0.01, "height on the flattened view {h}");
}

#[test]
fn measure_rejects_impossible_clicks_and_references() {
    let dir = common::tempdir();
    let eq = dir.path().join("eq.png");
    common::run_ok(&["synth", "-o", eq.to_str().unwrap(), "--size", "512x256", "--supersample", "1"]);
    let fe = dir.path().join("fe.png");
    common::run_ok(&[
        "synth",
        "-o",
        fe.to_str().unwrap(),
        "--size",
        "256x256",
        "--supersample",
        "1",
        "--projection",
        "fisheye",
    ]);
    let (eq, fe) = (eq.to_str().unwrap(), fe.to_str().unwrap());
    let m = |extra: &[&'static str]| {
        let mut a = vec!["measure", eq];
        a.extend_from_slice(extra);
        a
    };
    fails_cleanly(
        &m(&["--feet", "600,200", "--head", "256,100", "--camera-height", "150"]),
        "--feet = 600,200: outside the 512x256 image",
    );
    fails_cleanly(&m(&["--feet", "256,200", "--head", "256,-3", "--camera-height", "150"]), "--head = 256,-3");
    fails_cleanly(&m(&["--feet", "256,100", "--head", "256,90", "--camera-height", "150"]), "below the horizon");
    fails_cleanly(&m(&["--feet", "256,200", "--head", "256,210", "--camera-height", "150"]), "above the feet");
    fails_cleanly(&m(&["--feet", "256,200", "--head", "256,100", "--camera-height", "0"]), "--camera-height = 0");
    fails_cleanly(&m(&["--feet", "256,200", "--head", "256,100", "--camera-height", "-150"]), "--camera-height = -150");
    fails_cleanly(
        &m(&["--feet", "256,200", "--head", "256,100", "--tripod-spacing", "-60", "--tripod-foot", "256,250"]),
        "--tripod-spacing = -60",
    );
    fails_cleanly(
        &m(&["--feet", "256,200", "--head", "256,100", "--tripod-spacing", "60", "--tripod-foot", "256,100"]),
        "--tripod-foot",
    );
    fails_cleanly(
        &m(&[
            "--feet",
            "256,200",
            "--head",
            "256,100",
            "--reference-base",
            "300,200",
            "--reference-top",
            "300,220",
            "--reference-height",
            "200",
        ]),
        "--reference-top",
    );
    fails_cleanly(
        &m(&[
            "--feet",
            "256,200",
            "--head",
            "256,100",
            "--reference-base",
            "300,200",
            "--reference-top",
            "300,120",
            "--reference-height",
            "0",
        ]),
        "--reference-height = 0",
    );
    fails_cleanly(&m(&["--feet", "256,200", "--head", "256,100"]), "reference = missing");
    fails_cleanly(
        &m(&["--feet", "256,200", "--head", "256,100", "--camera-height", "150", "--click-sigma", "-1"]),
        "--click-sigma = -1",
    );
    fails_cleanly(
        &m(&["--feet", "256,200", "--head", "256,100", "--camera-height", "150", "--vertical", "10,10,10,10"]),
        "distinct",
    );
    // Outside the lens of a ceiling fisheye: a corner of the frame.
    fails_cleanly(
        &["measure", fe, "--projection", "fisheye", "--feet", "3,3", "--head", "128,20", "--camera-height", "250"],
        "--feet = 3,3: outside the lens",
    );
}

#[test]
fn measure_takes_the_camera_and_its_uncertainties_from_calibrate_and_says_what_dominates() {
    let dir = common::tempdir();
    let d = |n: &str| dir.path().join(n).to_string_lossy().to_string();
    common::run_ok(&[
        "synth",
        "-o",
        &d("f.png"),
        "--projection",
        "fisheye",
        "--size",
        "1024x1024",
        "--center",
        "515.3,507.6",
        "--radius",
        "480",
        "--fov",
        "180",
        "--camera-height",
        "275",
        "--pole",
        "120,150,175,3",
        "--scene-json",
        &d("scene.json"),
    ]);
    // calibrate finds the circle and writes its uncertainty into the camera block.
    common::run_ok(&["calibrate", &d("f.png"), "-o", &d("camera.toml")]);
    let block = std::fs::read_to_string(d("camera.toml")).unwrap();
    assert!(block.contains("center_sigma = [") && block.contains("radius_sigma = "), "{block}");
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(d("scene.json")).unwrap()).unwrap();
    let px = |k: usize| {
        let p = &doc["landmarks"][k]["pixel"];
        format!("{},{}", p[0].as_f64().unwrap(), p[1].as_f64().unwrap())
    };
    let base = [
        "measure",
        &d("f.png"),
        "--config",
        &d("camera.toml"),
        "--camera",
        "f",
        "--feet",
        &px(0),
        "--head",
        &px(1),
        "--camera-height",
        "275",
        "--camera-height-sigma",
        "2",
        "--fov-sigma",
        "1.5",
        "--camera-pitch-sigma",
        "0.5",
        "--camera-roll-sigma",
        "0.5",
        "--click-sigma",
        "1",
    ]
    .map(String::from)
    .to_vec();
    let args =
        |extra: &[&str]| -> Vec<String> { base.iter().cloned().chain(extra.iter().map(|s| s.to_string())).collect() };
    let ledger = d("ledger.jsonl");
    let a = args(&["--json", "--ledger", &ledger]);
    let out = common::run_ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let h = m["height"].as_f64().unwrap();
    let sigma = m["height_sigma"].as_f64().unwrap();
    assert!((h - 175.0).abs() < 2.0 * sigma.max(0.5), "height {h} ± {sigma}");
    let c = &m["height_sigma_contributions"];
    let mut sum = 0.0;
    for k in ["clicks", "circle", "lens", "tilt", "reference"] {
        let x = c[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {c}"));
        assert!(x > 0.0, "{k} is zero in {c}");
        sum += x * x;
    }
    assert!((sum.sqrt() - sigma).abs() < 1e-6 * sigma);
    let dominant = m["dominant"].as_str().unwrap();
    let largest = ["clicks", "circle", "lens", "tilt", "reference"]
        .into_iter()
        .max_by(|a, b| c[*a].as_f64().unwrap().total_cmp(&c[*b].as_f64().unwrap()))
        .unwrap();
    assert_eq!(dominant, largest);
    assert!(m["camera_model"]["radius_sigma"].is_number(), "{m}");
    eprintln!("rendered ceiling fisheye, calibrated circle: height {h:.1} ± {sigma:.2}, {c}, dominant {dominant}");

    // The ledger keeps the model with its uncertainties and the contributions.
    let text = std::fs::read_to_string(&ledger).unwrap();
    let rec: serde_json::Value = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|r| r["kind"] == "measure")
        .expect("a measure record");
    let body = &rec["body"];
    assert!(body["camera_model"]["center_sigma"].is_array(), "{rec}");
    assert_eq!(body["camera_model"]["fov_sigma"], 1.5);
    assert_eq!(body["result"]["dominant"], dominant);
    assert!(body["result"]["contributions"]["circle"].as_f64().unwrap() > 0.0);
    common::run_ok(&["verify", &ledger]);
    let py = std::process::Command::new("python3")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/verify_ledger.py"))
        .arg(&ledger)
        .output()
        .unwrap();
    assert!(py.status.success(), "verify_ledger.py: {}", String::from_utf8_lossy(&py.stderr));

    // The text says which source dominates.
    let out = common::run_ok(&base.iter().map(String::as_str).collect::<Vec<_>>());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("dominated by") && text.contains("height sigma from"), "{text}");

    // Camera-model uncertainties belong to the original image, not a flattened view.
    let bad = common::run(&[
        "measure",
        &d("f.png"),
        "--view",
        "flat",
        "--feet",
        "10,10",
        "--head",
        "10,5",
        "--camera-height",
        "275",
        "--fov-sigma",
        "1",
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("original image"));
    let neg = common::run(&[
        "measure",
        &d("f.png"),
        "--projection",
        "fisheye",
        "--feet",
        &px(0),
        "--head",
        &px(1),
        "--camera-height",
        "275",
        "--radius-sigma=-1",
    ]);
    assert!(!neg.status.success());
    assert!(String::from_utf8_lossy(&neg.stderr).contains("radius_sigma"), "{}", String::from_utf8_lossy(&neg.stderr));
}

#[test]
fn a_dual_fisheye_camera_propagates_each_lens_s_uncertainty() {
    // Theta-like dual fisheye on a tripod: the subject in front of the first lens. Only that
    // lens's circle and fov move the clicks, so only its sigmas contribute.
    let mut rng = Rng(8);
    let lens = |yaw: f64, cx: f64| flat360::config::LensSpec {
        center: Some([cx, 480.0]),
        radius: Some(470.0),
        fov: Some(195.0),
        yaw: Some(yaw),
        ..Default::default()
    };
    let truth = CameraSpec {
        projection: Some(ProjectionKind::DualFisheye),
        lens: Some(LensField::Lenses(vec![lens(0.0, 480.0), lens(180.0, 1440.0)])),
        ..CameraSpec::default()
    };
    let mut s = thesis(150.0, 150.0, 20.0);
    s.camera = truth.build(1920, 960).unwrap();
    let req = by_camera_height(&s, Clicking::Exact, 0.5, &mut rng);
    let mut spec = truth.clone();
    if let Some(LensField::Lenses(l)) = &mut spec.lens {
        for (i, l) in l.iter_mut().enumerate() {
            l.center_sigma = Some([1.0 + i as f64, 1.0]);
            l.radius_sigma = Some(2.0);
            l.fov_sigma = Some(1.0);
        }
    }
    let m = measure_with_model(&spec, 1920, 960, &req).unwrap();
    assert!((m.height - 180.0).abs() < 0.2, "{}", m.height);
    let c = m.contributions;
    assert!(c.circle > 0.0 && c.lens > 0.0 && c.clicks > 0.0, "{c:?}");
    // The second lens's sigmas alone change nothing.
    let mut second_only = truth.clone();
    if let Some(LensField::Lenses(l)) = &mut second_only.lens {
        l[1].center_sigma = Some([5.0, 5.0]);
        l[1].fov_sigma = Some(3.0);
    }
    let m2 = measure_with_model(&second_only, 1920, 960, &req).unwrap();
    assert!(m2.contributions.circle < 1e-9 && m2.contributions.lens < 1e-9, "{:?}", m2.contributions);
    // A camera-level fov_sigma applies to each lens.
    let shared = CameraSpec { fov_sigma: Some(1.0), ..truth.clone() };
    let m3 = measure_with_model(&shared, 1920, 960, &req).unwrap();
    assert!(m3.contributions.lens > 0.0);
    eprintln!("dual fisheye: {:.1} ± {:.2}, {:?}", m.height, m.height_sigma, c);
}

/// Truth within 2σ, and within 2σ of the uncorrelated propagation, over `n` trials of a
/// Kannala–Brandt ceiling camera whose fov and k1 were fitted with correlation `rho`.
fn kb_coverage(rho: f64, n: usize, seed: u64) -> (f64, f64) {
    let mut rng = Rng(seed);
    let sg = Sigmas { click: 0.5, center: 0.2, radius: 0.3, fov: 2.0, tilt: 0.1, reference: 0.5 };
    let scenes = [kb_ceiling(275.0, 250.0, 40.0, 175.0), kb_ceiling(300.0, 350.0, 200.0, 160.0)];
    let (mut with, mut without, mut total) = (0, 0, 0);
    for (s, truth) in &scenes {
        for _ in 0..n {
            let spec = believed_kb(truth, &sg, 0.03, rho, true, &mut rng);
            let req = jittered_request(s, &sg, &mut rng);
            let m = measure_with_model(&spec, 2048, 2048, &req).unwrap();
            let plain = CameraSpec { k_correlation: None, ..spec };
            let u = measure_with_model(&plain, 2048, 2048, &req).unwrap();
            let err = (m.height - s.subject.height).abs();
            total += 1;
            with += (err <= 2.0 * m.height_sigma) as usize;
            without += (err <= 2.0 * u.height_sigma) as usize;
        }
    }
    (with as f64 / total as f64, without as f64 / total as f64)
}

#[test]
fn the_lens_share_carries_the_correlation_of_fov_and_k1() {
    // The same measurement with fov and k1 correlated and not: the lens's share differs, and
    // the rest does not.
    let (s, truth) = kb_ceiling(275.0, 300.0, 40.0, 175.0);
    let mut rng = Rng(17);
    let req = by_camera_height(&s, Clicking::Exact, 0.5, &mut rng);
    let spec = |rho: Option<f64>| CameraSpec {
        fov_sigma: Some(2.0),
        k_sigma: Some([0.03, 0.0, 0.0, 0.0]),
        k_correlation: rho.map(|r| vec![vec![1.0, r], vec![r, 1.0]]),
        ..truth.clone()
    };
    let lens = |rho: Option<f64>| measure_with_model(&spec(rho), 2048, 2048, &req).unwrap().contributions;
    let (none, neg, pos) = (lens(None), lens(Some(-0.9)), lens(Some(0.9)));
    assert!((neg.lens - none.lens).abs() > 0.1 * none.lens, "{neg:?} vs {none:?}");
    assert!((pos.lens - none.lens).abs() > 0.1 * none.lens, "{pos:?} vs {none:?}");
    assert!((pos.lens - neg.lens).abs() > 0.2 * none.lens, "{pos:?} vs {neg:?}");
    assert_eq!(neg.clicks, none.clicks);

    // Jittered draws of correlated fov and k1: the full covariance is honest.
    for rho in [-0.9, 0.9] {
        let (with, without) = kb_coverage(rho, 150, 40 + (rho > 0.0) as u64);
        eprintln!("ρ {rho}: within 2σ {:.1} % with the correlation, {:.1} % without", with * 100.0, without * 100.0);
        assert!((0.90..=0.99).contains(&with), "ρ {rho}: 2σ coverage {with}");
    }
}

#[test]
fn a_bad_k_correlation_is_refused_in_one_line() {
    let dir = tempdir();
    let path = dir.path().join("camera.toml");
    let block = |m: &str| {
        format!(
            "[[camera]]\nname = \"c\"\nprojection = \"fisheye\"\nlens = \"kannala-brandt\"\nfov = 190\n\
             k = [-0.03, 0, 0, 0]\nk_sigma = [0.01, 0, 0, 0]\nk_correlation = {m}\n"
        )
    };
    for (m, expect) in [
        ("[[1.0, 0.5], [0.4, 1.0]]", "symmetric"),
        ("[[1.0, 1.5], [1.5, 1.0]]", "within"),
        ("[[1.0, 0.5, 0.1], [0.5, 1.0]]", "square"),
        ("[[0.9, 0.5], [0.5, 1.0]]", "diagonal"),
        ("[[1, 0.9, -0.9], [0.9, 1, 0.9], [-0.9, 0.9, 1]]", "positive semi-definite"),
    ] {
        std::fs::write(&path, block(m)).unwrap();
        let e = flat360::config::Config::load(&path).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("k_correlation") && e.contains(expect), "{m}: {e}");
        assert!(e.contains("camera.toml") && !e.contains('\n'), "{m}: {e}");
    }
    std::fs::write(&path, block("[[1.0, -0.95], [-0.95, 1.0]]")).unwrap();
    flat360::config::Config::load(&path).expect("a valid matrix");
}
