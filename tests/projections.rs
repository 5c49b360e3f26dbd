//! First-principles properties of every camera model: known directions land on known pixels,
//! and pixel → direction → pixel and direction → pixel → direction return where they started.

use flat360::config::{CameraSpec, LensField, LensKind, LensSpec, ProjectionKind, ViewSpec};
use flat360::geometry::{rad, Camera, Hit, Vec3};
use proptest::prelude::*;

fn cam(spec: CameraSpec, w: u32, h: u32) -> Camera {
    spec.build(w, h).expect("valid camera")
}

fn fisheye(lens: &str, fov: f64) -> CameraSpec {
    CameraSpec {
        projection: Some(ProjectionKind::Fisheye),
        lens: Some(LensField::Model(lens.parse().unwrap())),
        fov: Some(fov),
        ..CameraSpec::default()
    }
}

fn view(kind: &str, hfov: f64, az: f64, el: f64, roll: f64, w: u32, h: u32) -> Camera {
    let input = cam(CameraSpec::default(), 2048, 1024);
    ViewSpec {
        kind: Some(kind.parse().unwrap()),
        hfov: Some(hfov),
        azimuth: Some(az),
        elevation: Some(el),
        roll: Some(roll),
        size: Some([w, h]),
        ..ViewSpec::default()
    }
    .build(&input, "v")
    .expect("valid view")
    .camera
}

fn theta() -> CameraSpec {
    let lens = |c: [f64; 2], r: f64, yaw: f64, roll: f64| LensSpec {
        center: Some(c),
        radius: Some(r),
        fov: Some(190.0),
        yaw: Some(yaw),
        roll: Some(roll),
        ..LensSpec::default()
    };
    CameraSpec {
        projection: Some(ProjectionKind::DualFisheye),
        lens: Some(LensField::Lenses(vec![
            lens([462.0, 480.0], 462.0, 0.0, -90.0),
            lens([1460.0, 474.0], 460.0, 180.0, 90.0),
        ])),
        ..CameraSpec::default()
    }
}

/// Every camera model, as input and as view, with a name for messages.
fn cameras() -> Vec<(&'static str, Camera)> {
    let kb = CameraSpec {
        projection: Some(ProjectionKind::Fisheye),
        lens: Some(LensField::Model(LensKind::KannalaBrandt)),
        k: Some([0.03, -0.004, 0.0006, -0.00004]),
        fov: Some(190.0),
        center: Some([1300.0, 960.0]),
        radius: Some(940.0),
        camera_yaw: Some(30.0),
        camera_pitch: Some(4.0),
        ..CameraSpec::default()
    };
    vec![
        ("equirect", cam(CameraSpec::default(), 2048, 1024)),
        (
            "equirect tilted",
            cam(
                CameraSpec {
                    camera_yaw: Some(20.0),
                    camera_pitch: Some(5.0),
                    camera_roll: Some(-3.0),
                    ..Default::default()
                },
                3840,
                1920,
            ),
        ),
        ("fisheye equidistant", cam(fisheye("equidistant", 185.0), 2048, 2048)),
        ("fisheye equisolid", cam(fisheye("equisolid", 180.0), 2048, 2048)),
        ("fisheye stereographic", cam(fisheye("stereographic", 180.0), 1024, 1024)),
        ("fisheye orthographic", cam(fisheye("orthographic", 180.0), 1024, 1024)),
        ("fisheye kannala-brandt", cam(kb, 2592, 1944)),
        ("dual fisheye", cam(theta(), 1920, 1080)),
        (
            "flat input",
            cam(
                CameraSpec { projection: Some(ProjectionKind::Flat), fov: Some(100.0), ..Default::default() },
                1280,
                720,
            ),
        ),
        (
            "cylindrical input",
            cam(CameraSpec { projection: Some(ProjectionKind::Cylindrical), ..Default::default() }, 2048, 1024),
        ),
        ("flat view", view("flat", 75.0, 135.0, -30.0, 10.0, 1280, 960)),
        ("cylindrical view", view("cylindrical", 360.0, 40.0, -35.0, 0.0, 3000, 600)),
        ("cylinder-flat view", view("cylinder-flat", 100.0, -60.0, 0.0, 0.0, 800, 1024)),
        ("partial equirect view", view("equirect", 200.0, 30.0, -10.0, 5.0, 1000, 600)),
        ("fisheye view", view("fisheye", 200.0, 0.0, -90.0, 0.0, 800, 800)),
    ]
}

fn angle_between(a: Vec3, b: Vec3) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, .. ProptestConfig::default() })]

    #[test]
    fn pixel_to_direction_to_pixel(fu in 0.0f64..1.0, fv in 0.0f64..1.0) {
        for (name, c) in cameras() {
            let (u, v) = (fu * c.width as f64, fv * c.height as f64);
            let Some(d) = c.direction(u, v) else { continue };
            let back: Vec<(f64, f64)> = match c.locate(d) {
                Hit::One(a, b) => vec![(a, b)],
                Hit::Blend { first, second, .. } => vec![first, second],
                Hit::Miss => panic!("{name}: ({u}, {v}) sees {d:?} but does not find it again"),
            };
            let du = |a: f64| if c.wraps_horizontally() { (a - u + 1.5 * c.width as f64).rem_euclid(c.width as f64) - 0.5 * c.width as f64 } else { a - u };
            prop_assert!(
                back.iter().any(|(a, b)| du(*a).abs() < 1e-6 && (b - v).abs() < 1e-6),
                "{}: ({}, {}) came back as {:?}", name, u, v, back
            );
        }
    }

    #[test]
    fn direction_to_pixel_to_direction(a in -180.0f64..180.0, e in -89.9f64..89.9) {
        let d = Vec3::from_angles(rad(a), rad(e));
        for (name, c) in cameras() {
            let places: Vec<(f64, f64)> = match c.locate(d) {
                Hit::One(u, v) => vec![(u, v)],
                Hit::Blend { first, second, .. } => vec![first, second],
                Hit::Miss => continue,
            };
            for (u, v) in places {
                let back = c.direction(u, v).expect("a located pixel has a direction");
                prop_assert!(angle_between(d, back) <= 1e-9, "{}: {} rad off", name, angle_between(d, back));
            }
        }
    }
}

#[test]
fn known_points_land_where_the_spec_says() {
    let eq = cam(CameraSpec::default(), 2048, 1024);
    // Azimuth 90° is three quarters across an equirectangular image, on the horizon row.
    assert_eq!(eq.locate(Vec3::from_angles(rad(90.0), 0.0)), Hit::One(1536.0, 512.0));
    assert_eq!(eq.locate(Vec3::new(0.0, 0.0, 1.0)), Hit::One(1024.0, 512.0));
    // Azimuth 180° wraps to the left edge.
    assert_eq!(eq.locate(Vec3::from_angles(rad(180.0), 0.0)), Hit::One(0.0, 512.0));

    let fe = cam(fisheye("equidistant", 180.0), 2048, 2048);
    // The nadir is the centre of a ceiling fisheye.
    assert_eq!(fe.locate(Vec3::new(0.0, -1.0, 0.0)), Hit::One(1024.0, 1024.0));
    // Image top = azimuth 0, image right = azimuth 90°; the horizon is the 180° circle's edge.
    let Hit::One(u, v) = fe.locate(Vec3::from_angles(0.0, rad(-45.0))) else { panic!() };
    assert!((u - 1024.0).abs() < 1e-9 && (v - 512.0).abs() < 1e-9, "({u}, {v})");
    let Hit::One(u, v) = fe.locate(Vec3::from_angles(rad(90.0), rad(-45.0))) else { panic!() };
    assert!((u - 1536.0).abs() < 1e-9 && (v - 1024.0).abs() < 1e-9, "({u}, {v})");
    // Above the horizon a 180° ceiling lens sees nothing.
    assert_eq!(fe.locate(Vec3::from_angles(0.3, rad(5.0))), Hit::Miss);

    // A flat view's centre pixel looks along its azimuth and elevation.
    let fl = view("flat", 90.0, 45.0, -30.0, 0.0, 1920, 1080);
    let (a, e) = fl.direction(960.0, 540.0).unwrap().angles();
    assert!((a - rad(45.0)).abs() < 1e-12 && (e - rad(-30.0)).abs() < 1e-12);
    // Its left edge is hfov/2 to the left at the centre row (when level).
    let fl = view("flat", 90.0, 0.0, 0.0, 0.0, 1920, 1080);
    let (a, _) = fl.direction(0.0, 540.0).unwrap().angles();
    assert!((a + rad(45.0)).abs() < 1e-12);
}

#[test]
fn dual_fisheye_blends_only_in_the_overlap_and_weights_fall_to_zero_at_each_edge() {
    let c = cam(theta(), 1920, 1080);
    // Straight ahead and straight behind: one lens only.
    assert!(matches!(c.locate(Vec3::new(0.0, 0.0, 1.0)), Hit::One(..)));
    assert!(matches!(c.locate(Vec3::new(0.0, 0.0, -1.0)), Hit::One(..)));
    // At azimuth 90° both 190° lenses see the direction, equally.
    let Hit::Blend { weight, .. } = c.locate(Vec3::new(1.0, 0.0, 0.0)) else { panic!("no blend at 90°") };
    assert!((weight - 0.5).abs() < 1e-9, "{weight}");
    // Approaching the first lens's edge (95° from its axis) its weight goes to zero.
    let mut last = 1.0;
    for k in 0..=10 {
        let a = 85.0 + k as f64;
        match c.locate(Vec3::from_angles(rad(a), 0.0)) {
            Hit::Blend { weight, .. } => {
                assert!(weight <= last + 1e-12, "weight rises at {a}°");
                last = weight;
            }
            Hit::One(..) => assert!(k == 0 || k == 10, "single lens inside the overlap at {a}°"),
            Hit::Miss => panic!("nothing sees azimuth {a}°"),
        }
    }
    assert!(last < 0.01);
}
