//! Small pictures of outputs for the report: at most [`MAX_WIDTH`] pixels wide, JPEG, made
//! only from a file that still has its recorded SHA-256 (so the picture shows what the ledger
//! records, or nothing). A still is decoded by `media::still`; a video output shows its first
//! frame, decoded by `media::video`.

use super::case::{Evidence, Output};
use super::document::Figure;
use crate::config::OutputFormat;
use crate::media::{still, video};
use crate::remap::Plane;
use std::path::Path;

/// The widest thumbnail, pixels.
pub(super) const MAX_WIDTH: u32 = 240;
/// The tallest thumbnail, pixels.
pub(super) const MAX_HEIGHT: u32 = 180;
const QUALITY: u8 = 82;

/// A thumbnail of `o` with its caption, or why there is none.
pub(super) fn of_output(o: &Output, evidence: &Evidence, caption: Vec<String>) -> Result<Figure, String> {
    let recorded = o.recorded.as_deref().ok_or("no path recorded")?;
    let plane = if o.is_still() {
        let bytes = evidence.read_recorded(recorded, o.size, &o.sha256)?;
        still::decode(&bytes, recorded).map_err(|e| e.to_string())?
    } else if o.is_video() {
        let found = evidence.check_recorded(recorded, o.size, &o.sha256)?;
        first_frame(&found)?
    } else {
        return Err("not a picture".into());
    };
    let small = shrink(&plane);
    let jpeg = still::encode(&small, OutputFormat::Jpeg, QUALITY).map_err(|e| e.to_string())?;
    Ok(Figure { jpeg, width: small.width, height: small.height, caption })
}

fn first_frame(path: &Path) -> Result<Plane, String> {
    let src = path.to_str().ok_or("a path that is not UTF-8")?;
    let f = video::frame_at(src, video::FrameTarget::Index(0)).map_err(|e| e.to_string())?;
    video::to_rgb(&f.planes, f.full_range).map_err(|e| e.to_string())
}

/// The plane shrunk to fit [`MAX_WIDTH`] × [`MAX_HEIGHT`] by averaging whole boxes of source
/// pixels (never enlarged), as RGB.
pub(super) fn shrink(p: &Plane) -> Plane {
    let (w, h) = (p.width.max(1), p.height.max(1));
    let scale = (MAX_WIDTH as f64 / w as f64).min(MAX_HEIGHT as f64 / h as f64).min(1.0);
    let tw = ((w as f64 * scale).round() as u32).max(1);
    let th = ((h as f64 * scale).round() as u32).max(1);
    let c = p.channels.max(1) as usize;
    let mut out = Vec::with_capacity(tw as usize * th as usize * 3);
    for ty in 0..th {
        let y0 = (ty as u64 * h as u64 / th as u64) as u32;
        let y1 = (((ty as u64 + 1) * h as u64 / th as u64) as u32).max(y0 + 1).min(h);
        for tx in 0..tw {
            let x0 = (tx as u64 * w as u64 / tw as u64) as u32;
            let x1 = (((tx as u64 + 1) * w as u64 / tw as u64) as u32).max(x0 + 1).min(w);
            let mut sum = [0u64; 3];
            let mut n = 0u64;
            for y in y0..y1 {
                for x in x0..x1 {
                    let i = (y as usize * p.width as usize + x as usize) * c;
                    let px = p.data.get(i..i + c).unwrap_or(&[0, 0, 0]);
                    for (k, s) in sum.iter_mut().enumerate() {
                        *s += *px.get(if c >= 3 { k } else { 0 }).unwrap_or(&0) as u64;
                    }
                    n += 1;
                }
            }
            out.extend(sum.iter().map(|s| (s / n.max(1)) as u8));
        }
    }
    Plane::from_raw(tw, th, 3, out).unwrap_or_else(|| Plane::filled(1, 1, &[0, 0, 0]))
}
