//! Still images: decoding into RGB planes and encoding planes into PNG, JPEG or TIFF.
//!
//! PNG output is deterministic (fixed compression settings, no timestamps), so the same
//! pixels always give the same file bytes — `verify --reproduce` relies on that.

use crate::config::OutputFormat;
use crate::error::{Error, Result};
use crate::remap::{Plane, MAX_SOURCE_SIDE};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::codecs::tiff::TiffEncoder;
use image::{ExtendedColorType, ImageEncoder, ImageReader};
use std::io::{BufWriter, Write};
use std::path::Path;

/// Most pixels a still may have (a 16K × 8K panorama is 134 million): a small file that
/// claims more is refused before memory is given to it.
pub const MAX_SOURCE_PIXELS: u64 = 200_000_000;

/// Most memory the image decoder may take for one image.
const MAX_DECODED_BYTES: u64 = 1 << 30;

/// The still format of `path`'s extension, if it has one flat360 writes.
pub fn format_of(path: &Path) -> Option<OutputFormat> {
    let ext = path.extension()?.to_str()?;
    OutputFormat::parse(ext).filter(|f| f.is_still())
}

/// True when `path` names a still image flat360 reads.
pub fn is_still(path: &Path) -> bool {
    format_of(path).is_some()
}

/// Decodes a still image into an RGB plane.
pub fn read(path: &Path) -> Result<Plane> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::decode(path, "not a regular file (a folder, a device or a pipe is never read)"));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode(&bytes, path)
}

/// Decodes image bytes (any format the image crate recognises) into an RGB plane.
pub fn decode(bytes: &[u8], path: &Path) -> Result<Plane> {
    let derr = |reason: String| Error::decode(path.to_path_buf(), reason);
    if bytes.is_empty() {
        return Err(derr("empty file".into()));
    }
    let mut reader =
        ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format().map_err(|e| derr(e.to_string()))?;
    match reader.format() {
        None => return Err(derr("not a JPEG, PNG or TIFF image".into())),
        Some(image::ImageFormat::Jpeg) if !jpeg_is_complete(bytes) => {
            return Err(derr("truncated JPEG: no end-of-image marker after the last scan".into()))
        }
        Some(_) => {}
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SOURCE_SIDE);
    limits.max_image_height = Some(MAX_SOURCE_SIDE);
    limits.max_alloc = Some(MAX_DECODED_BYTES);
    reader.limits(limits);
    let header =
        ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format().map_err(|e| derr(e.to_string()))?;
    let (w, h) = header.into_dimensions().map_err(|e| derr(e.to_string()))?;
    if w as u64 * h as u64 > MAX_SOURCE_PIXELS {
        return Err(derr(format!(
            "{w}x{h} is {} megapixels; at most {} are decoded",
            w as u64 * h as u64 / 1_000_000,
            MAX_SOURCE_PIXELS / 1_000_000
        )));
    }
    let img = reader.decode().map_err(|e| derr(e.to_string()))?;
    let rgb = img.into_rgb8();
    let (w, h) = rgb.dimensions();
    if w == 0 || h == 0 {
        return Err(derr(format!("image size {w}x{h}")));
    }
    Plane::from_raw(w, h, 3, rgb.into_raw()).ok_or_else(|| derr("inconsistent pixel buffer".into()))
}

/// True when a JPEG's last scan (SOS, `FF DA`) is followed by an end-of-image marker
/// (`FF D9`). The JPEG decoder fills a cut-off scan with grey instead of failing; evidence must
/// not be flattened from a partial file without saying so. Markers cannot occur inside
/// entropy-coded data (0xFF is stuffed there), so the last SOS is the main image's.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    let last_sos = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]);
    match last_sos {
        Some(at) => bytes[at..].windows(2).any(|w| w == [0xFF, 0xD9]),
        None => false,
    }
}

/// Encodes an RGB (or grey) plane as `format` into bytes.
pub fn encode(plane: &Plane, format: OutputFormat, quality: u8) -> Result<Vec<u8>> {
    let color = match plane.channels {
        1 => ExtendedColorType::L8,
        3 => ExtendedColorType::Rgb8,
        4 => ExtendedColorType::Rgba8,
        c => return Err(Error::Unsupported(format!("cannot encode {c}-channel images"))),
    };
    let mut out = Vec::new();
    let res = match format {
        OutputFormat::Png => PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
            .write_image(&plane.data, plane.width, plane.height, color),
        OutputFormat::Jpeg => {
            let rgb_only = if plane.channels == 4 { drop_alpha(plane) } else { plane.clone() };
            let color = if rgb_only.channels == 1 { ExtendedColorType::L8 } else { ExtendedColorType::Rgb8 };
            JpegEncoder::new_with_quality(&mut out, quality).write_image(
                &rgb_only.data,
                rgb_only.width,
                rgb_only.height,
                color,
            )
        }
        OutputFormat::Tiff => {
            let mut cur = std::io::Cursor::new(&mut out);
            TiffEncoder::new(&mut cur).write_image(&plane.data, plane.width, plane.height, color)
        }
        other => return Err(Error::Unsupported(format!("{other} is not a still-image format"))),
    };
    res.map_err(|e| Error::Internal(format!("the image encoder failed: {e}")))?;
    Ok(out)
}

fn drop_alpha(p: &Plane) -> Plane {
    let data = p.data.chunks_exact(4).flat_map(|px| [px[0], px[1], px[2]]).collect();
    Plane { width: p.width, height: p.height, channels: 3, data }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, flushed to disk,
/// then renamed into place. An existing file of that name is replaced only when complete.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let werr = |e: std::io::Error| Error::encode(path.to_path_buf(), e.to_string());
    let file = std::fs::File::create(&tmp).map_err(werr)?;
    let mut w = BufWriter::new(file);
    let done = w.write_all(bytes).and_then(|_| w.flush());
    let file = w.into_inner().map_err(|e| werr(e.into_error()))?;
    if let Err(e) = done.and_then(|_| file.sync_all()) {
        let _ = std::fs::remove_file(&tmp);
        return Err(werr(e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        werr(e)
    })
}

/// Encodes `plane` in the format of `path`'s extension and writes it atomically.
pub fn write(path: &Path, plane: &Plane, quality: u8) -> Result<()> {
    let format = format_of(path).ok_or_else(|| {
        Error::param("output", path.display(), "unknown image extension: use .png, .jpg, .jpeg, .tif or .tiff")
    })?;
    let bytes = encode(plane, format, quality)?;
    write_atomic(path, &bytes)
}
