//! The stages between a decoded frame and its written views. For still images this is one
//! step per view: fetch the view's remap table from the cache, build the antialiasing pyramid
//! the table needs, remap. Video adds decode and encode stages around the same step.

pub mod frame_views;
pub mod frames;
pub mod lag;
pub mod reproduce;
pub mod stop;
pub mod video;

pub use frame_views::{flatten_video_frame, preview_video_frame, FlatView};
pub use stop::Stop;

/// Bounds the work of this process to `n` threads: the remapping and rendering pool and the
/// video decoders (`--threads`, or `daemon.threads` for `run`).
pub fn bound_threads(n: usize) {
    // Only the first call can set the global pool; later ones (tests) keep it.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    crate::media::video::set_decoder_threads(n);
}

use crate::config::ViewPlan;
use crate::error::Result;
use crate::geometry::Camera;
use crate::remap::{remap, Lut, LutCache, Origin, Plane, Pyramid};
use std::sync::Arc;

/// One rendered view of one frame.
pub struct Rendered {
    /// The view's pixels.
    pub plane: Plane,
    /// The table that produced it.
    pub lut: Arc<Lut>,
    /// Where the table came from.
    pub origin: Origin,
}

/// Renders every view of `plans` from one source frame, sharing the pyramid between views.
pub fn render_views(cache: &LutCache, input: &Camera, plans: &[ViewPlan], src: &Plane) -> Result<Vec<Rendered>> {
    let mut luts = Vec::with_capacity(plans.len());
    for p in plans {
        luts.push(cache.get(input, &p.camera, p.interp, p.antialias)?);
    }
    let levels = luts.iter().map(|(l, _)| l.levels).max().unwrap_or(0);
    let pyramid = Pyramid::new(src, levels);
    plans
        .iter()
        .zip(luts)
        .map(|(p, (lut, origin))| {
            let bg: Vec<u8> = match src.channels {
                1 => vec![p.background[0]],
                3 => p.background.to_vec(),
                4 => vec![p.background[0], p.background[1], p.background[2], 255],
                c => vec![0; c as usize],
            };
            let plane = remap(&lut, &pyramid, &bg)?;
            Ok(Rendered { plane, lut, origin })
        })
        .collect()
}
