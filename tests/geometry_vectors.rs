//! SPEC §2 reference points (computed by an implementation independent of this project):
//! world direction → source pixel for a dozen cameras, output pixel → direction for each view.

use flat360::config::{CameraSpec, LensField, LensKind, LensSpec, Mount, ProjectionKind, ViewSpec};
use flat360::geometry::{rad, Hit, Vec3};
use serde_json::Value;

fn vectors() -> Value {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/geometry_vectors.json"))
        .expect("fixture present");
    serde_json::from_str(&text).expect("valid JSON")
}

fn num(v: &Value, k: &str) -> Option<f64> {
    v.get(k).and_then(Value::as_f64)
}

fn spec_of(params: &Value) -> CameraSpec {
    let projection = params["projection"].as_str().unwrap_or("equirect");
    // The Theta S lens cases are single lenses facing `yaw` with the circle rolled by `roll`.
    let single_lens = projection.starts_with("fisheye (");
    CameraSpec {
        projection: Some(if single_lens { ProjectionKind::Fisheye } else { projection.parse().unwrap() }),
        lens: params["lens"].as_str().map(|s| LensField::Model(s.parse().unwrap())),
        fov: num(params, "fov"),
        center: params["center"].as_array().map(|a| [a[0].as_f64().unwrap(), a[1].as_f64().unwrap()]),
        radius: num(params, "radius"),
        mount: if single_lens { Some(Mount::Wall) } else { params["mount"].as_str().map(|m| m.parse().unwrap()) },
        camera_yaw: num(params, "camera_yaw").or(num(params, "yaw")),
        camera_pitch: num(params, "camera_pitch"),
        camera_roll: num(params, "camera_roll").or(num(params, "roll")),
        ..CameraSpec::default()
    }
}

/// The fixture's angles are rounded to 1e-6°: allow 1e-6 px plus what that rounding moves the
/// pixel (the local image scale times 5e-7° along each angle).
fn rounding_tolerance(cam: &flat360::geometry::Camera, p: &Value) -> f64 {
    let (a, e) = (num(p, "azimuth").unwrap(), num(p, "elevation").unwrap());
    let at = |da: f64, de: f64| match cam.locate(Vec3::from_angles(rad(a + da), rad(e + de))) {
        Hit::One(u, v) => Some((u, v)),
        _ => None,
    };
    let (Some(c), Some(x), Some(y)) = (at(0.0, 0.0), at(5e-7, 0.0), at(0.0, 5e-7)) else { return 1e-6 };
    let moved = |q: (f64, f64)| (q.0 - c.0).abs().max((q.1 - c.1).abs());
    1e-6 + moved(x) + moved(y)
}

#[test]
fn world_directions_land_on_the_reference_pixels() {
    let v = vectors();
    let mut checked = 0;
    for case in v["camera"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let (w, h) = (case["width"].as_u64().unwrap() as u32, case["height"].as_u64().unwrap() as u32);
        let cam = spec_of(&case["params"]).build(w, h).unwrap_or_else(|e| panic!("{name}: {e}"));
        for p in case["points"].as_array().unwrap() {
            let d = Vec3::from_angles(rad(num(p, "azimuth").unwrap()), rad(num(p, "elevation").unwrap()));
            let hit = cam.locate(d);
            match (num(p, "u"), num(p, "v"), hit) {
                (None, None, Hit::Miss) => {}
                (Some(u), Some(vv), Hit::One(gu, gv)) => {
                    let tol = rounding_tolerance(&cam, p);
                    assert!(
                        (u - gu).abs() < tol && (vv - gv).abs() < tol,
                        "{name}: expected ({u}, {vv}), got ({gu}, {gv}), tolerance {tol}"
                    );
                }
                (eu, ev, got) => panic!("{name}: expected {eu:?},{ev:?}, got {got:?} for {p}"),
            }
            checked += 1;
        }
    }
    assert!(checked >= 250, "only {checked} points");
}

#[test]
fn the_theta_s_pair_as_one_dual_fisheye_camera_reproduces_both_lenses() {
    let v = vectors();
    let cases: Vec<&Value> = v["camera"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["name"].as_str().unwrap().starts_with("theta-s live"))
        .collect();
    assert_eq!(cases.len(), 2);
    let lens = |c: &Value| LensSpec {
        center: Some([c["params"]["center"][0].as_f64().unwrap(), c["params"]["center"][1].as_f64().unwrap()]),
        radius: num(&c["params"], "radius"),
        fov: num(&c["params"], "fov"),
        lens: Some(LensKind::Equidistant),
        yaw: num(&c["params"], "yaw"),
        roll: num(&c["params"], "roll"),
        ..LensSpec::default()
    };
    let spec = CameraSpec {
        projection: Some(ProjectionKind::DualFisheye),
        lens: Some(LensField::Lenses(vec![lens(cases[0]), lens(cases[1])])),
        ..CameraSpec::default()
    };
    let cam = spec.build(1920, 1080).unwrap();
    for (k, case) in cases.iter().enumerate() {
        let single = spec_of(&case["params"]).build(1920, 1080).unwrap();
        for p in case["points"].as_array().unwrap() {
            let tol = rounding_tolerance(&single, p);
            let (Some(u), Some(vv)) = (num(p, "u"), num(p, "v")) else { continue };
            let d = Vec3::from_angles(rad(num(p, "azimuth").unwrap()), rad(num(p, "elevation").unwrap()));
            let got = match cam.locate(d) {
                Hit::One(gu, gv) => vec![(gu, gv)],
                Hit::Blend { first, second, .. } => vec![first, second],
                Hit::Miss => vec![],
            };
            assert!(
                got.iter().any(|(gu, gv)| (u - gu).abs() < tol && (vv - gv).abs() < tol),
                "lens {k}: expected ({u}, {vv}) among {got:?}"
            );
        }
    }
}

#[test]
fn output_pixels_look_along_the_reference_directions() {
    let v = vectors();
    let input = CameraSpec::default().build(3840, 1920).unwrap();
    let mut checked = 0;
    for case in v["view"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let spec = ViewSpec {
            kind: case["type"].as_str().map(|k| k.parse().unwrap()),
            azimuth: num(case, "azimuth"),
            elevation: num(case, "elevation"),
            roll: num(case, "roll"),
            hfov: num(case, "hfov"),
            size: Some([case["width"].as_u64().unwrap() as u32, case["height"].as_u64().unwrap() as u32]),
            ..ViewSpec::default()
        };
        let plan = spec.build(&input, "v").unwrap_or_else(|e| panic!("{name}: {e}"));
        for p in case["points"].as_array().unwrap() {
            let d = plan.camera.direction(num(p, "u").unwrap(), num(p, "v").unwrap()).expect("a direction");
            let (a, e) = d.angles();
            let (ea, ee) = (num(p, "azimuth").unwrap(), num(p, "elevation").unwrap());
            let da = (flat360::geometry::deg(a) - ea + 540.0).rem_euclid(360.0) - 180.0;
            assert!(da.abs() < 1e-6, "{name}: azimuth {ea} vs {}", flat360::geometry::deg(a));
            assert!(
                (flat360::geometry::deg(e) - ee).abs() < 1e-6,
                "{name}: elevation {ee} vs {}",
                flat360::geometry::deg(e)
            );
            checked += 1;
        }
    }
    assert!(checked >= 100);
}
