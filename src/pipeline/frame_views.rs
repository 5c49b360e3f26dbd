//! The one way a decoded video frame becomes views (SPEC §5: the same bytes whichever route):
//! each view's luma and chroma tables, the planes remapped in YUV 4:2:0 straight from the
//! decoder, then YUV→RGB by FFmpeg's scaler. The daemon and `flatten VIDEO` (the video
//! pipeline's image writers), `extract`, `verify --reproduce` and `serve` all come here, so
//! a frame and a view give one picture whoever asked for it.

use super::video::{background_yuv, preview_luts, render_yuv, yuv_luts, YuvLuts};
use crate::config::ViewPlan;
use crate::error::{Error, Result};
use crate::geometry::Camera;
use crate::media::video::{to_rgb, VideoFrame};
use crate::remap::{LutCache, Plane};

/// One view of one video frame, flattened.
pub struct FlatView {
    /// The view in packed RGB, as written to a still.
    pub rgb: Plane,
    /// The tables that made it.
    pub luts: YuvLuts,
}

/// Flattens `frame` (seen by `input`) into every view of `plans`, the way every route does.
pub fn flatten_video_frame(
    cache: &LutCache,
    input: &Camera,
    plans: &[ViewPlan],
    frame: &VideoFrame,
) -> Result<Vec<FlatView>> {
    use rayon::prelude::*;
    let luts = plans.par_iter().map(|p| yuv_luts(cache, input, p)).collect::<Result<Vec<_>>>()?;
    flatten_with(luts, plans, frame)
}

/// A preview of one view of `frame` while the view moves (`flat360 serve`): the same
/// rendering as [`flatten_video_frame`] from preview tables (`Lut::build_preview`, sample
/// positions within a quarter source pixel). Never exported: what is kept comes from
/// [`flatten_video_frame`].
pub fn preview_video_frame(input: &Camera, plan: &ViewPlan, frame: &VideoFrame) -> Result<Plane> {
    let luts = preview_luts(input, plan)?;
    let mut views = flatten_with(vec![luts], std::slice::from_ref(plan), frame)?;
    views.pop().map(|v| v.rgb).ok_or_else(|| Error::Internal("a view was not rendered".into()))
}

fn flatten_with(luts: Vec<YuvLuts>, plans: &[ViewPlan], frame: &VideoFrame) -> Result<Vec<FlatView>> {
    use rayon::prelude::*;
    let views: Vec<(&YuvLuts, [u8; 3])> =
        luts.iter().zip(plans).map(|(l, p)| (l, background_yuv(p.background, frame.full_range))).collect();
    let planes = render_yuv(frame, &views)?;
    if planes.len() != plans.len() {
        return Err(Error::Internal("a view was not rendered".into()));
    }
    planes
        .par_iter()
        .zip(luts.par_iter())
        .map(|(p, l)| Ok(FlatView { rgb: to_rgb(p, frame.full_range)?, luts: l.clone() }))
        .collect()
}
