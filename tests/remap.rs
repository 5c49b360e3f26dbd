//! Remap tables and sampling: the cache (hit, miss, corruption, staleness), determinism
//! across thread counts, table size, antialiasing, and kernels against first principles.

mod common;

use flat360::config::{CameraSpec, ProjectionKind, ViewSpec};
use flat360::geometry::Camera;
use flat360::remap::{
    remap, remap_at, remap_planes_at, remap_together_at, Antialias, CpuLevel, Interp, Kind, Lut, LutCache, Origin,
    Plane, Pyramid,
};
use flat360::synth::Scene;

fn equirect(w: u32, h: u32) -> Camera {
    CameraSpec::default().build(w, h).unwrap()
}

fn flat(input: &Camera, az: f64, hfov: f64, w: u32, h: u32) -> Camera {
    ViewSpec { azimuth: Some(az), hfov: Some(hfov), size: Some([w, h]), ..ViewSpec::default() }
        .build(input, "v")
        .unwrap()
        .camera
}

#[test]
fn cache_hits_misses_and_rejects_damaged_or_stale_files() {
    let dir = common::tempdir();
    let input = equirect(1024, 512);
    let view = flat(&input, 30.0, 90.0, 320, 180);
    let args = (Interp::Bicubic, Antialias::Auto);

    let cache = LutCache::on_disk(dir.path());
    let (built, o) = cache.get(&input, &view, args.0, args.1).unwrap();
    assert_eq!(o, Origin::Built);
    assert_eq!(cache.get(&input, &view, args.0, args.1).unwrap().1, Origin::Memory);

    // A new process (a fresh cache on the same folder) reads the file.
    let (read, o) = LutCache::on_disk(dir.path()).get(&input, &view, args.0, args.1).unwrap();
    assert_eq!(o, Origin::Disk);
    assert_eq!(*read, *built);

    // Another parameter is another table.
    let other = flat(&input, 31.0, 90.0, 320, 180);
    assert_eq!(LutCache::on_disk(dir.path()).get(&input, &other, args.0, args.1).unwrap().1, Origin::Built);

    // Flip one byte in the middle of the file: detected, rebuilt, replaced.
    let file =
        LutCache::on_disk(dir.path()).file_of(&flat360::remap::LutKey::new(&input, &view, args.0, args.1)).unwrap();
    let mut bytes = std::fs::read(&file).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&file, &bytes).unwrap();
    let (again, o) = LutCache::on_disk(dir.path()).get(&input, &view, args.0, args.1).unwrap();
    assert_eq!(o, Origin::Built, "a corrupt cache file must not be trusted");
    assert_eq!(*again, *built);
    assert_eq!(LutCache::on_disk(dir.path()).get(&input, &view, args.0, args.1).unwrap().1, Origin::Disk);

    // A truncated file, and a file whose checksum is right but whose key belongs to another
    // table (a stale or misplaced file), are rejected too.
    std::fs::write(&file, &bytes[..bytes.len() / 3]).unwrap();
    assert_eq!(LutCache::on_disk(dir.path()).get(&input, &view, args.0, args.1).unwrap().1, Origin::Built);
    let other_file =
        LutCache::on_disk(dir.path()).file_of(&flat360::remap::LutKey::new(&input, &other, args.0, args.1)).unwrap();
    std::fs::copy(&other_file, &file).unwrap();
    let (fixed, o) = LutCache::on_disk(dir.path()).get(&input, &view, args.0, args.1).unwrap();
    assert_eq!(o, Origin::Built, "a table filed under another key must not be used");
    assert_eq!(*fixed, *built);

    // A file of an older layout (its eighth byte counts layouts) is rebuilt, not misread.
    let mut old = std::fs::read(&file).unwrap();
    old[7] = 0;
    std::fs::write(&file, &old).unwrap();
    assert_eq!(LutCache::on_disk(dir.path()).get(&input, &view, args.0, args.1).unwrap().1, Origin::Built);
    assert_eq!(LutCache::on_disk(dir.path()).get(&input, &view, args.0, args.1).unwrap().1, Origin::Disk);
}

fn scene_image(cam: &Camera) -> Plane {
    Scene::default().render(cam, 1)
}

#[test]
fn output_is_identical_for_one_and_two_threads() {
    let input = equirect(1024, 512);
    let src = scene_image(&input);
    for interp in Interp::ALL {
        let view = flat(&input, 200.0, 100.0, 400, 300);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let lut = Lut::build(&input, &view, interp, Antialias::Auto).unwrap();
                let pyr = Pyramid::new(&src, lut.levels);
                (lut.sha256(), remap(&lut, &pyr, &[0, 0, 0]).unwrap())
            })
        };
        let (h1, a) = run(1);
        let (h2, b) = run(2);
        assert_eq!(h1, h2, "{interp}: tables differ between thread counts");
        assert!(a == b, "{interp}: output differs between thread counts");
    }
}

#[test]
fn tables_take_at_most_eight_bytes_per_pixel_without_blending() {
    let input = equirect(3840, 1920);
    let view = flat(&input, 0.0, 90.0, 1920, 1080);
    for interp in [Interp::Bilinear, Interp::Bicubic] {
        let lut = Lut::build(&input, &view, interp, Antialias::Auto).unwrap();
        let bpp = lut.bytes_per_pixel();
        eprintln!("{interp}: {bpp:.3} B per output pixel");
        assert!(bpp <= 8.0, "{interp}: {bpp} B per pixel");
    }
}

#[test]
fn sampling_a_linear_ramp_is_exact_for_every_kernel() {
    // Every kernel reproduces a linear function between pixel centres (bilinear exactly,
    // the cubic and Lanczos kernels up to their partition-of-unity rounding).
    let (w, h) = (256u32, 64u32);
    let data: Vec<u8> = (0..h).flat_map(|_| (0..w).map(|i| i as u8)).collect();
    let src = Plane::from_raw(w, h, 1, data).unwrap();
    let input = CameraSpec { projection: Some(ProjectionKind::Flat), fov: Some(90.0), ..Default::default() }
        .build(w, h)
        .unwrap();
    // A view that shifts by a quarter pixel: a flat view of the same flat camera, slightly turned.
    let view = ViewSpec { hfov: Some(90.0), size: Some([w, h]), azimuth: Some(0.05), ..ViewSpec::default() }
        .build(&input, "v")
        .unwrap()
        .camera;
    for interp in [Interp::Bilinear, Interp::Bicubic, Interp::Lanczos3] {
        let lut = Lut::build(&input, &view, interp, Antialias::Off).unwrap();
        let out = remap(&lut, &Pyramid::new(&src, 0), &[0]).unwrap();
        let mut worst = 0.0f64;
        for j in 0..h {
            for i in 8..w - 8 {
                let e = lut.entry((j * w + i) as usize);
                if e.kind() != Kind::Interior {
                    continue;
                }
                // The exact sample position from the table: first tap + centre offset + phase.
                let taps = interp.taps() as f64;
                let u = e.x as f64 + (taps / 2.0 - 1.0) + e.fx as f64 / 256.0 + 0.5;
                let expect = u - 0.5;
                worst = worst.max((out.data[(j * w + i) as usize] as f64 - expect).abs());
            }
        }
        assert!(worst <= 0.5 + 1e-9, "{interp}: off by {worst}");
    }
}

#[test]
fn antialiasing_suppresses_aliasing_when_the_view_shrinks_the_source() {
    // One-pixel vertical stripes, seen by a view 6× smaller: point sampling aliases into
    // strong low-frequency bands, the antialiased view is close to the mean grey.
    let (w, h) = (2048u32, 1024u32);
    let data: Vec<u8> = (0..h).flat_map(|_| (0..w).map(|i| if i % 2 == 0 { 0 } else { 255 })).collect();
    let src = Plane::from_raw(w, h, 1, data).unwrap();
    let input = equirect(w, h);
    let view = flat(&input, 10.0, 90.0, 54, 40);
    let spread = |aa: Antialias| {
        let lut = Lut::build(&input, &view, Interp::Bilinear, aa).unwrap();
        let out = remap(&lut, &Pyramid::new(&src, lut.levels), &[0]).unwrap();
        let mean = out.data.iter().map(|v| *v as f64).sum::<f64>() / out.data.len() as f64;
        (out.data.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / out.data.len() as f64).sqrt()
    };
    let (off, auto) = (spread(Antialias::Off), spread(Antialias::Auto));
    eprintln!("stripe spread: off {off:.1}, auto {auto:.1}");
    assert!(off > 20.0, "the test pattern should alias without filtering ({off})");
    assert!(auto < off / 4.0, "antialiasing left {auto} of {off}");
}

#[test]
fn background_fills_what_the_lens_does_not_see() {
    let fe = CameraSpec { projection: Some(ProjectionKind::Fisheye), fov: Some(180.0), ..Default::default() }
        .build(256, 256)
        .unwrap();
    let src = Plane::filled(256, 256, &[200, 200, 200]);
    // Looking at the horizon and above: the upper half lies outside a 180° ceiling lens.
    let view = flat(&fe, 0.0, 90.0, 64, 64);
    let lut = Lut::build(&fe, &view, Interp::Bicubic, Antialias::Auto).unwrap();
    let out = remap(&lut, &Pyramid::new(&src, lut.levels), &[10, 20, 30]).unwrap();
    assert_eq!(out.pixel(32, 5), &[10, 20, 30]);
    assert_eq!(out.pixel(32, 60), &[200, 200, 200]);
}

/// The SIMD levels this CPU has, each to be compared with [`CpuLevel::Scalar`].
fn simd_levels() -> &'static [CpuLevel] {
    &CpuLevel::supported()[1..]
}

#[test]
fn simd_kernels_are_byte_identical_to_the_scalar_reference_on_random_tables() {
    use flat360::remap::Entry;
    eprintln!("SIMD levels of this CPU: {:?}", simd_levels());
    let mut seed = 0x1234_5678_9abc_def0u64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    let (sw, sh) = (301u32, 157u32);
    let src = Plane::from_raw(sw, sh, 1, (0..sw * sh).map(|_| (next() & 0xFF) as u8).collect()).unwrap();
    let pyr = Pyramid::new(&src, 0);
    for (interp, interior_only) in Interp::ALL.iter().flat_map(|i| [(*i, false), (*i, true)]) {
        let n = interp.taps() as i64;
        let (w, h) = (203u32, 61u32);
        let entries: Vec<Entry> = (0..w * h)
            .map(|_| {
                let r = next();
                // Mostly interior, with edges (including right at the borders) and background.
                // Mixed: some taps beyond the borders; interior-only: every group takes the SIMD path.
                let (x, y) = if interior_only {
                    ((r % (sw as u64 - n as u64)) as i64, ((r >> 16) % (sh as u64 - n as u64)) as i64)
                } else {
                    ((r % (sw as u64 + 8)) as i64 - 4, ((r >> 16) % (sh as u64 + 8)) as i64 - 4)
                };
                let interior = x >= 0 && y >= 0 && x + n <= sw as i64 && y + n <= sh as i64;
                let kind = if (r >> 40) % 17 == 0 {
                    Kind::Background
                } else if interior {
                    Kind::Interior
                } else {
                    Kind::Edge
                };
                Entry { x: x as i16, y: y as i16, fx: (r >> 24) as u8, fy: (r >> 32) as u8, kind: kind as u8, level: 0 }
            })
            .collect();
        let lut = Lut::from_entries(w, h, sw, sh, interp, next() % 2 == 0, 0, &entries).unwrap();
        let scalar = remap_at(&lut, &pyr, &[7], CpuLevel::Scalar).unwrap();
        for &level in simd_levels() {
            let simd = remap_at(&lut, &pyr, &[7], level).unwrap();
            assert!(scalar == simd, "{interp}: {level} output differs from the scalar reference");
        }
        // Without a level, the best this CPU has; a level it lacks is lowered to that.
        assert!(remap(&lut, &pyr, &[7]).unwrap() == scalar, "{interp}: the default level differs");
        assert!(remap_at(&lut, &pyr, &[7], CpuLevel::Vbmi).unwrap() == scalar, "{interp}: the widest level differs");
    }
}

/// The table build and packing use AVX2 where they may; the table is the same, byte for
/// byte, at every level: views with pyramid levels, across the equirect seam, through the
/// pole, and a dual-fisheye view with blends.
#[test]
fn tables_are_the_same_at_every_cpu_level() {
    use flat360::config::{LensField, LensSpec};
    let eq = equirect(1024, 512);
    let lens = |cx: f64, yaw: f64, roll: f64| LensSpec {
        center: Some([cx, 240.0]),
        radius: Some(235.0),
        fov: Some(190.0),
        yaw: Some(yaw),
        roll: Some(roll),
        ..LensSpec::default()
    };
    let dual = CameraSpec {
        projection: Some(ProjectionKind::DualFisheye),
        lens: Some(LensField::Lenses(vec![lens(240.0, 0.0, -90.0), lens(720.0, 180.0, 90.0)])),
        ..CameraSpec::default()
    }
    .build(960, 480)
    .unwrap();
    let pole = ViewSpec { elevation: Some(80.0), hfov: Some(60.0), size: Some([480, 480]), ..ViewSpec::default() }
        .build(&eq, "v")
        .unwrap()
        .camera;
    let cases = [
        (&eq, flat(&eq, 0.0, 90.0, 640, 360)),
        (&eq, flat(&eq, 45.0, 150.0, 96, 64)),
        (&eq, flat(&eq, 180.0, 100.0, 250, 142)),
        (&eq, pole),
        (&dual, flat(&dual, 90.0, 120.0, 320, 240)),
    ];
    for (input, view) in &cases {
        for interp in Interp::ALL {
            let scalar = Lut::build_at(input, view, interp, Antialias::Auto, CpuLevel::Scalar).unwrap();
            for &level in CpuLevel::supported() {
                let lut = Lut::build_at(input, view, interp, Antialias::Auto, level).unwrap();
                assert!(lut == scalar, "{interp} {}x{}: the table built at {level} differs", view.width, view.height);
                assert_eq!(lut.to_bytes(), scalar.to_bytes(), "{interp}: the bytes of the table built at {level}");
                assert_eq!(lut.window_share(), scalar.window_share(), "{interp}: packed differently at {level}");
            }
            assert_eq!(Lut::build(input, view, interp, Antialias::Auto).unwrap().sha256(), scalar.sha256());
        }
    }
}

/// Real views move slowly through their source, so most groups of pixels take the SIMD
/// kernels' window path (rows loaded once, bytes permuted) rather than gathers; random tables
/// above rarely do. Every kernel at every SIMD level gives the scalar reference's bytes.
#[test]
fn simd_kernels_are_byte_identical_to_the_scalar_reference_on_real_views() {
    let mut seed = 0x0bad_cafe_dead_beefu64;
    let eq = equirect(1024, 512);
    let src = Plane::from_raw(
        1024,
        512,
        1,
        (0..1024 * 512)
            .map(|_| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                (seed & 0xFF) as u8
            })
            .collect(),
    )
    .unwrap();
    // Upsampling, about one to one, through the pole, and a view small enough for pyramid levels.
    // A width that is not a multiple of the packed groups' sixteen pixels.
    let views = [
        (0.0, 90.0, 640, 360),
        (120.0, 120.0, 320, 240),
        (0.0, 60.0, 480, 480),
        (45.0, 150.0, 96, 64),
        (10.0, 70.0, 250, 142),
    ];
    for (az, hfov, w, h) in views {
        let mut cam = flat(&eq, az, hfov, w, h);
        if w == 480 {
            cam = ViewSpec { elevation: Some(80.0), hfov: Some(hfov), size: Some([w, h]), ..ViewSpec::default() }
                .build(&eq, "v")
                .unwrap()
                .camera;
        }
        for interp in Interp::ALL {
            let lut = Lut::build(&eq, &cam, interp, Antialias::Auto).unwrap();
            let pyr = Pyramid::new(&src, lut.levels);
            let scalar = remap_at(&lut, &pyr, &[7], CpuLevel::Scalar).unwrap();
            // Two planes through one table (as U and V are) give each plane's own result.
            let other = Plane::from_raw(1024, 512, 1, src.data.iter().map(|v| v.wrapping_mul(7)).collect()).unwrap();
            let pyr2 = Pyramid::new(&other, lut.levels);
            let scalar2 = remap_at(&lut, &pyr2, &[9], CpuLevel::Scalar).unwrap();
            for &level in CpuLevel::supported() {
                let out = remap_at(&lut, &pyr, &[7], level).unwrap();
                assert!(out == scalar, "{interp} view az {az} hfov {hfov} {w}x{h}: SIMD level {level} differs");
                let both = remap_planes_at(&lut, &[&pyr, &pyr2], &[7, 9], level).unwrap();
                assert!(
                    both[0] == scalar && both[1] == scalar2,
                    "{interp} view az {az} {w}x{h}: two planes at once differ at level {level}"
                );
            }
            let both = flat360::remap::remap_planes(&lut, &[&pyr, &pyr2], &[7, 9]).unwrap();
            assert!(both[0] == scalar && both[1] == scalar2, "{interp} view az {az} {w}x{h}: default level differs");
        }
    }
}

/// Remap outputs take buffers given back by earlier planes without clearing them first, so
/// every kernel must write every pixel — background beyond the lens and blended overlaps
/// included. The same view rendered into buffers that held 0x00 and 0xFF is the same.
#[test]
fn every_output_pixel_is_written_whatever_the_reused_buffer_held() {
    use flat360::config::{LensField, LensSpec};
    let (w, h) = (640u32, 480u32);
    let lens = |cx: f64, yaw: f64, roll: f64| LensSpec {
        center: Some([cx, 240.0]),
        radius: Some(235.0),
        fov: Some(190.0),
        yaw: Some(yaw),
        roll: Some(roll),
        ..LensSpec::default()
    };
    let cameras = [
        // Looking at the horizon from a ceiling lens: the top of the view is background.
        CameraSpec { projection: Some(ProjectionKind::Fisheye), fov: Some(180.0), ..Default::default() }
            .build(512, 512)
            .unwrap(),
        // Looking sideways at a dual-fisheye pair: the lenses' overlap is blended.
        CameraSpec {
            projection: Some(ProjectionKind::DualFisheye),
            lens: Some(LensField::Lenses(vec![lens(240.0, 0.0, -90.0), lens(720.0, 180.0, 90.0)])),
            ..CameraSpec::default()
        }
        .build(960, 480)
        .unwrap(),
        equirect(1024, 512),
    ];
    for cam in &cameras {
        let (sw, sh) = (cam.width, cam.height);
        let src = Plane::from_raw(sw, sh, 1, (0..sw * sh).map(|i| (i * 7 % 251) as u8).collect()).unwrap();
        let view = flat(cam, 90.0, 120.0, w, h);
        for interp in Interp::ALL {
            let lut = Lut::build(cam, &view, interp, Antialias::Auto).unwrap();
            assert!(!lut.blends.is_empty() || sw != 960, "the dual-fisheye view should cross the overlap");
            let pyr = Pyramid::new(&src, lut.levels);
            for &level in CpuLevel::supported() {
                let render = |stale: u8| {
                    for _ in 0..2 {
                        let mut p = Plane::for_overwrite(w, h, 1);
                        p.data.iter_mut().for_each(|v| *v = stale);
                        drop(p);
                    }
                    (
                        remap_at(&lut, &pyr, &[7], level).unwrap(),
                        remap_planes_at(&lut, &[&pyr, &pyr], &[7, 9], level).unwrap(),
                    )
                };
                let (zeros, ones) = (render(0x00), render(0xFF));
                assert!(zeros.0 == ones.0, "{interp}, {sw}x{sh}, SIMD level {level}: unwritten pixels");
                assert!(zeros.1 == ones.1, "{interp}, {sw}x{sh}, SIMD level {level}: unwritten pixels (two planes)");
            }
        }
    }
}

/// Views of an equirect camera at azimuths a whole number of source columns apart see the same
/// source shifted: the cache gives them one copy of their per-pixel window data. The entries,
/// and so every pixel rendered, are those of tables built alone.
#[test]
fn views_at_other_azimuths_share_window_data_and_render_the_same() {
    let eq = equirect(1024, 512);
    // One channel, as the Y, U and V planes of video are: the kernels that read window data.
    let rgb = scene_image(&eq);
    let src = Plane::from_raw(1024, 512, 1, rgb.data.iter().step_by(3).copied().collect()).unwrap();
    let cache = LutCache::in_memory();
    let get = |az: f64, el: f64| {
        let view = ViewSpec {
            azimuth: Some(az),
            elevation: Some(el),
            hfov: Some(90.0),
            size: Some([640, 360]),
            ..ViewSpec::default()
        }
        .build(&eq, "v")
        .unwrap()
        .camera;
        let (shared, _) = cache.get(&eq, &view, Interp::Bicubic, Antialias::Auto).unwrap();
        (shared, Lut::build(&eq, &view, Interp::Bicubic, Antialias::Auto).unwrap())
    };
    // 90° is 256 columns here; 180° also moves some groups across the seam (those become explicit).
    let tables: Vec<_> = [(0.0, 0.0), (90.0, 0.0), (180.0, 0.0), (-90.0, 0.0), (0.0, 40.0)]
        .into_iter()
        .map(|(az, el)| get(az, el))
        .collect();
    for (k, (shared, alone)) in tables.iter().enumerate() {
        assert!(**shared == *alone, "table {k}: sharing changed an entry");
        assert_eq!(shared.to_bytes(), alone.to_bytes());
        let pyr = Pyramid::new(&src, alone.levels);
        let reference = remap_at(alone, &pyr, &[0], CpuLevel::Scalar).unwrap();
        for &level in CpuLevel::supported() {
            assert!(remap_at(shared, &pyr, &[0], level).unwrap() == reference, "table {k}: rendered differently");
            let pair = remap_planes_at(shared, &[&pyr, &pyr], &[0, 0], level).unwrap();
            assert!(pair[0] == reference && pair[1] == reference, "table {k}: rendered differently in pairs, {level}");
        }
    }
    for k in 1..4 {
        assert!(tables[k].0.shares_lanes_with(&tables[0].0), "azimuth view {k} keeps its own copy");
    }
    // All five views row by row together, of one source and of two, give each view's own.
    let pyr = Pyramid::new(&src, tables.iter().map(|t| t.1.levels).max().unwrap());
    let other = Plane::from_raw(1024, 512, 1, src.data.iter().map(|v| v.wrapping_mul(7)).collect()).unwrap();
    let pyr2 = Pyramid::new(&other, pyr.extra());
    let luts: Vec<&Lut> = tables.iter().map(|t| &*t.0).collect();
    let scalar: Vec<_> = tables
        .iter()
        .map(|(_, alone)| {
            (
                remap_at(alone, &pyr, &[3], CpuLevel::Scalar).unwrap(),
                remap_at(alone, &pyr2, &[5], CpuLevel::Scalar).unwrap(),
            )
        })
        .collect();
    for &level in CpuLevel::supported() {
        let one = remap_together_at(&luts, &[&pyr], &[&[3u8][..]; 5], level).unwrap();
        let two = remap_together_at(&luts, &[&pyr, &pyr2], &[&[3u8, 5][..]; 5], level).unwrap();
        for (k, (a, b)) in scalar.iter().enumerate() {
            assert!(one[k][0] == *a, "view {k} rendered with the others differs at {level}");
            assert!(two[k][0] == *a && two[k][1] == *b, "view {k}, two sources, at {level}");
        }
    }
    let one = flat360::remap::remap_together(&luts, &[&pyr], &[&[3u8][..]; 5]).unwrap();
    assert!(one.iter().zip(&scalar).all(|(o, s)| o[0] == s.0), "the default level differs");
    assert!(!tables[4].0.shares_lanes_with(&tables[0].0), "a view looking up is another shape of source");

    // A table equal to another shifted, but for a few pixels: it shares, and the groups of
    // those pixels keep their own entries.
    let base = &tables[0].1;
    let (w, h) = (base.width, base.height);
    let mut entries: Vec<_> = (0..(w * h) as usize)
        .map(|i| {
            let mut e = base.entry(i);
            e.x = (e.x + 100) % 1024;
            e
        })
        .collect();
    for i in [5usize, 700, 641 * 200 + 3] {
        entries[i].fx = entries[i].fx.wrapping_add(77);
    }
    let make = || Lut::from_entries(w, h, 1024, 512, Interp::Bicubic, true, base.levels, &entries).unwrap();
    let (mut shifted, alone) = (make(), make());
    assert!(shifted.share_lanes(base) && shifted.shares_lanes_with(base));
    assert!(shifted == alone, "sharing changed an entry");
    let pyr = Pyramid::new(&src, base.levels);
    let reference = remap_at(&alone, &pyr, &[0], CpuLevel::Scalar).unwrap();
    for &level in CpuLevel::supported() {
        let out = remap_at(&shifted, &pyr, &[0], level).unwrap();
        assert!(out == reference, "the shifted table rendered differently at {level}");
    }
    // Unrelated tables of the same size do not share.
    let mut other = tables[4].1.clone();
    assert!(!other.share_lanes(base));
}

/// Tables are held packed (windows of sixteen pixels, or explicit entries); packing gives
/// back every entry exactly, and the serialised form is the entries', so a table survives its
/// cache file unchanged.
#[test]
fn packed_tables_give_back_every_entry_and_survive_serialisation() {
    let eq = equirect(1024, 512);
    for (az, hfov, w, h) in [(0.0, 90.0, 250u32, 142u32), (170.0, 160.0, 203, 61)] {
        for interp in [Interp::Bilinear, Interp::Lanczos3] {
            let lut = Lut::build(&eq, &flat(&eq, az, hfov, w, h), interp, Antialias::Auto).unwrap();
            let entries: Vec<_> = (0..(w * h) as usize).map(|i| lut.entry(i)).collect();
            let again = Lut::from_entries(w, h, 1024, 512, interp, lut.wrap, lut.levels, &entries).unwrap();
            let mut row = vec![flat360::remap::Entry::default(); w as usize];
            for j in 0..h as usize {
                again.row_entries(j, &mut row);
                assert_eq!(row[..], entries[j * w as usize..(j + 1) * w as usize], "{interp} row {j}");
            }
            // An ordinary view is nearly all windows; a 160° view across the seam far fewer.
            if hfov < 100.0 {
                assert!(lut.window_share() > 0.9, "{interp}: {:.2} of the groups are windows", lut.window_share());
            }
            let back = Lut::from_bytes(&lut.to_bytes(), interp).unwrap();
            assert!(back == lut, "{interp}: a table read back differs");
            assert_eq!(back.sha256(), lut.sha256());
        }
    }
}

#[test]
fn interpolated_cells_stay_within_their_tolerance_of_the_exact_positions() {
    use flat360::geometry::Hit;
    let eq = equirect(3840, 1920);
    let fisheye = CameraSpec { projection: Some(ProjectionKind::Fisheye), fov: Some(190.0), ..Default::default() }
        .build(2048, 2048)
        .unwrap();
    let view = |input: &Camera, elevation: f64, hfov: f64, w: u32, h: u32| {
        ViewSpec { elevation: Some(elevation), hfov: Some(hfov), size: Some([w, h]), ..ViewSpec::default() }
            .build(input, "v")
            .unwrap()
            .camera
    };
    // The reference view, the equirect seam behind the camera (a small, wide view, so strongly
    // curved that the build takes a finer grid), a steep view through the nadir, a fisheye
    // input with the lens edge in view.
    let cases = [
        ("reference", &eq, flat(&eq, 0.0, 90.0, 1920, 1080)),
        ("seam", &eq, flat(&eq, 180.0, 100.0, 800, 600)),
        ("nadir", &eq, view(&eq, -80.0, 120.0, 640, 480)),
        ("fisheye edge", &fisheye, view(&fisheye, -5.0, 120.0, 640, 360)),
    ];
    for (name, input, view) in cases {
        for interp in [Interp::Bilinear, Interp::Bicubic] {
            let lut = Lut::build(input, &view, interp, Antialias::Off).unwrap();
            let taps = interp.taps() as f64;
            let mut worst = 0.0f64;
            let w = view.width as usize;
            for j in 0..view.height as usize {
                for i in 0..w {
                    let e = lut.entry(j * w + i);
                    let hit = view.direction(i as f64 + 0.5, j as f64 + 0.5).map(|d| input.locate(d));
                    let Some(Hit::One(u, v)) = hit else { continue };
                    if e.kind() == Kind::Background {
                        worst = f64::INFINITY;
                        continue;
                    }
                    let pu = e.x as f64 + taps / 2.0 - 1.0 + e.fx as f64 / 256.0 + 0.5;
                    let pv = e.y as f64 + taps / 2.0 - 1.0 + e.fy as f64 / 256.0 + 0.5;
                    let mut du = (pu - u).abs();
                    du = du.min((du - input.width as f64).abs());
                    worst = worst.max(du).max((pv - v).abs());
                }
            }
            eprintln!("{name} {interp}: worst position error {worst:.5} px");
            // The tolerance checked in every cell, plus the 1/256-pixel phase quantisation.
            assert!(worst <= 2.0 * flat360::remap::GRID_TOLERANCE + 1.0 / 512.0, "{name} {interp}: {worst} px");
        }
    }
}

/// Inputs AFL++ found (`make fuzz`, target `lut`): a length that overflowed and sizes that made
/// the reader allocate 34 GB. Each is refused, never a panic or an abort. The first byte picks
/// the kernel, as in the fuzz target.
#[test]
fn remap_tables_found_by_the_fuzzer_are_refused() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad/lut");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let data = std::fs::read(e.unwrap().path()).unwrap();
        let (k, body) = data.split_first().unwrap();
        let interp = Interp::ALL[*k as usize % Interp::ALL.len()];
        assert!(Lut::from_bytes(body, interp).is_none());
        n += 1;
    }
    assert!(n >= 2);
}
