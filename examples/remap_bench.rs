//! The reference job of SPEC §6 for flat360 alone: a 3840×1920 equirectangular YUV 4:2:0 frame
//! to a 1920×1080 flat view (hfov 90°), per kernel, on 1 and 2 threads; the table build; the
//! table size; four views of one frame. Prints one `name value unit` line per figure, which
//! `bench/run.sh` reads to compute the ratios against FFmpeg's v360 and OpenCV.
//!
//!     cargo run --release --example remap_bench [FRAMES]

use flat360::config::{CameraSpec, ViewSpec};
use flat360::media::video::VideoFrame;
use flat360::pipeline::video::{render_yuv, yuv_luts, YuvLuts};
use flat360::remap::{Antialias, Interp, Lut, LutCache, Plane};
use std::time::Instant;

/// One view to render: its tables and background.
type Job<'a> = (&'a YuvLuts, [u8; 3]);

fn frame() -> VideoFrame {
    frame_k(0)
}

fn frame_k(k0: u32) -> VideoFrame {
    // A deterministic textured frame (the content does not change the work).
    let plane = |w: u32, h: u32, k: u32| {
        let data = (0..w * h).map(|i| ((i % w) * 7 + (i / w) * 13 + (k + 3 * k0) * 31) as u8).collect();
        Plane { width: w, height: h, channels: 1, data }
    };
    VideoFrame {
        index: 0,
        pts: Some(0),
        time_base: (1, 30),
        time: 0.0,
        planes: [plane(3840, 1920, 0), plane(1920, 960, 1), plane(1920, 960, 2)],
        full_range: false,
        key: true,
    }
}

fn main() {
    let frames: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(60);
    let f = frame();
    let input = CameraSpec::default().build(3840, 1920).unwrap();
    let view = |az: f64, interp: &str| {
        ViewSpec {
            azimuth: Some(az),
            hfov: Some(90.0),
            size: Some([1920, 1080]),
            interp: Some(interp.parse().unwrap()),
            antialias: Some(flat360::remap::Antialias::Off),
            ..Default::default()
        }
        .build(&input, "v")
        .unwrap()
    };
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            // Table build (luma table for the 1920×1080 view), best of 3.
            let plan = view(0.0, "bilinear");
            let best = (0..3)
                .map(|_| {
                    let t = Instant::now();
                    let l = Lut::build(&input, &plan.camera, Interp::Bilinear, Antialias::Off).unwrap();
                    std::hint::black_box(&l);
                    t.elapsed().as_secs_f64()
                })
                .fold(f64::MAX, f64::min);
            println!("table_build_t{threads} {:.2} ms", best * 1e3);
            for interp in ["nearest", "bilinear", "bicubic", "lanczos3"] {
                let plan = view(0.0, interp);
                let luts = yuv_luts(&LutCache::in_memory(), &input, &plan).unwrap();
                if threads == 1 {
                    let bytes = luts.luma.bytes_per_pixel();
                    println!("table_bytes_per_pixel_{interp} {bytes:.2} B");
                }
                let _ = render_yuv(&f, &[(&luts, [16, 128, 128])]).unwrap();
                let t = Instant::now();
                for _ in 0..frames {
                    std::hint::black_box(render_yuv(&f, &[(&luts, [16, 128, 128])]).unwrap());
                }
                println!("remap_{interp}_t{threads} {:.3} ms", t.elapsed().as_secs_f64() * 1e3 / frames as f64);
            }
            // Four bilinear views of one frame.
            let cache = LutCache::in_memory();
            let luts: Vec<_> = [0.0, 90.0, 180.0, 270.0]
                .iter()
                .map(|a| yuv_luts(&cache, &input, &view(*a, "bilinear")).unwrap())
                .collect();
            let args: Vec<_> = luts.iter().map(|l| (l, [16u8, 128, 128])).collect();
            let one = [(&luts[0], [16u8, 128, 128])];
            // The same with a new frame each time (three frames in turn, as a decoder delivers
            // them), so that neither case keeps its source in the cache.
            let fresh = [frame_k(1), frame_k(2), frame_k(3)];
            // One view and four views alternate in rounds, each keeping its best round: on a
            // shared machine, load that comes and goes then falls on both alike.
            let mut best = [f64::MAX; 4];
            let per_round = (frames / 5).max(1);
            for _ in 0..5 {
                let cases: [(&[Job<'_>], bool); 4] = [(&one, false), (&args, false), (&one, true), (&args, true)];
                for (slot, (views, new_frame)) in cases.into_iter().enumerate() {
                    // One frame untimed first, so each case starts with its own tables warm.
                    std::hint::black_box(render_yuv(&f, views).unwrap());
                    let t = Instant::now();
                    for k in 0..per_round {
                        let fr = if new_frame { &fresh[k % 3] } else { &f };
                        std::hint::black_box(render_yuv(fr, views).unwrap());
                    }
                    best[slot] = best[slot].min(t.elapsed().as_secs_f64() * 1e3 / per_round as f64);
                }
            }
            println!("remap_same_1view_bilinear_t{threads} {:.3} ms", best[0]);
            println!("remap_4views_bilinear_t{threads} {:.3} ms", best[1]);
            println!("remap_fresh_1view_bilinear_t{threads} {:.3} ms", best[2]);
            println!("remap_fresh_4views_bilinear_t{threads} {:.3} ms", best[3]);
        });
    }
}
