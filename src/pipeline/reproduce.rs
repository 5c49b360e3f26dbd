//! Re-creates an output from the recipe its record holds (the input file and its hash, the
//! camera and view exactly as given, the output format), for `verify --reproduce`. It lives in
//! the pipeline, above `provenance`: the ledger's verifier only receives it as a
//! [`crate::provenance::Reproducer`] from the command that wires the two together.

use crate::config::{CameraSpec, OutputFormat, ViewSpec};
use crate::error::{Error, Result};
use crate::media::still;
use crate::pipeline::{flatten_video_frame, render_views};
use crate::provenance::{absolute, record};
use crate::remap::LutCache;
use serde_json::{json, Value};
use std::path::Path;

/// The recipe of a still `flatten` output.
pub fn still_recipe(
    input: &Path,
    input_sha256: &str,
    camera: &CameraSpec,
    view: &ViewSpec,
    format: OutputFormat,
    quality: u8,
) -> Value {
    json!({
        "op": "flatten-still",
        "input": { "path": absolute(input).to_string_lossy(), "sha256": input_sha256 },
        "camera": camera,
        "view": view,
        "format": format,
        "quality": quality,
    })
}

fn field<'a>(recipe: &'a Value, key: &str) -> Result<&'a Value> {
    recipe.get(key).ok_or_else(|| Error::param("recipe", key, "missing from the record"))
}

/// The bytes the recipe produces from its input, which is at `input` now: the verifier
/// resolves the recipe's recorded input as it resolves every recorded path (relative to the
/// ledger's folder, or under `--root`), so a moved case folder re-creates its outputs.
pub fn output_bytes(recipe: &Value, input: &Path) -> Result<Vec<u8>> {
    match recipe["op"].as_str() {
        Some("flatten-still") => still_output(recipe, input),
        Some("extract-frame") => extract_output(recipe, input),
        Some("flatten-video-frame") => video_frame_output(recipe, input),
        other => Err(Error::param("recipe.op", other.unwrap_or("none"), "not a recipe flat360 knows")),
    }
}

fn specs(recipe: &Value) -> Result<(CameraSpec, Option<ViewSpec>, OutputFormat, u8)> {
    let camera: CameraSpec = serde_json::from_value(field(recipe, "camera")?.clone())
        .map_err(|e| Error::param("recipe.camera", "…", e.to_string()))?;
    let view = match recipe.get("view") {
        None | Some(Value::Null) => None,
        Some(v) => {
            Some(serde_json::from_value(v.clone()).map_err(|e| Error::param("recipe.view", "…", e.to_string()))?)
        }
    };
    let format = recipe["format"]
        .as_str()
        .and_then(OutputFormat::parse)
        .ok_or_else(|| Error::param("recipe.format", recipe["format"].clone(), "unknown"))?;
    let quality = recipe["quality"].as_u64().unwrap_or(95).clamp(1, 100) as u8;
    Ok((camera, view, format, quality))
}

/// The recorded frame of a recorded video, checked against the input's hash when recorded.
fn recorded_frame(recipe: &Value, path: &Path) -> Result<crate::media::video::VideoFrame> {
    let input = field(recipe, "input")?;
    if let Some(sum) = input["sha256"].as_str() {
        let (got, _) = record::sha256_file(path).map_err(|e| Error::io(path, e))?;
        if got != sum {
            return Err(Error::decode(path.to_path_buf(), "input no longer matches its recorded SHA-256"));
        }
    }
    let index = recipe["frame"].as_u64().ok_or_else(|| Error::param("recipe.frame", "missing", "needed"))?;
    crate::media::video::frame_of_file(path, crate::media::video::FrameTarget::Index(index))
}

fn extract_output(recipe: &Value, input: &Path) -> Result<Vec<u8>> {
    let frame = recorded_frame(recipe, input)?;
    let (camera, view, format, quality) = specs(recipe)?;
    let Some(view) = view else {
        let rgb = crate::media::video::to_rgb(&frame.planes, frame.full_range)?;
        return still::encode(&rgb, format, quality);
    };
    one_view(&frame, &camera, &view, format, quality)
}

fn video_frame_output(recipe: &Value, input: &Path) -> Result<Vec<u8>> {
    let frame = recorded_frame(recipe, input)?;
    let (camera, view, format, quality) = specs(recipe)?;
    let view = view.ok_or_else(|| Error::param("recipe.view", "missing", "needed"))?;
    one_view(&frame, &camera, &view, format, quality)
}

/// One view of a video frame, flattened as every route flattens it.
fn one_view(
    frame: &crate::media::video::VideoFrame,
    camera: &CameraSpec,
    view: &ViewSpec,
    format: OutputFormat,
    quality: u8,
) -> Result<Vec<u8>> {
    let cam = camera.build(frame.width(), frame.height())?;
    let plan = view.build(&cam, "view")?;
    let views = flatten_video_frame(&LutCache::in_memory(), &cam, std::slice::from_ref(&plan), frame)?;
    let first = views.first().ok_or_else(|| Error::Internal("nothing rendered".into()))?;
    still::encode(&first.rgb, format, quality)
}

fn still_output(recipe: &Value, path: &Path) -> Result<Vec<u8>> {
    let input = field(recipe, "input")?;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if Some(record::sha256_hex(&bytes).as_str()) != input["sha256"].as_str() {
        return Err(Error::decode(path.to_path_buf(), "input no longer matches its recorded SHA-256"));
    }
    let src = still::decode(&bytes, path)?;
    let camera: CameraSpec = serde_json::from_value(field(recipe, "camera")?.clone())
        .map_err(|e| Error::param("recipe.camera", "…", e.to_string()))?;
    let view: ViewSpec = serde_json::from_value(field(recipe, "view")?.clone())
        .map_err(|e| Error::param("recipe.view", "…", e.to_string()))?;
    let format = recipe["format"]
        .as_str()
        .and_then(OutputFormat::parse)
        .ok_or_else(|| Error::param("recipe.format", recipe["format"].clone(), "unknown"))?;
    let quality = recipe["quality"].as_u64().unwrap_or(95).clamp(1, 100) as u8;
    let cam = camera.build(src.width, src.height)?;
    let plan = view.build(&cam, "view")?;
    let rendered = render_views(&LutCache::in_memory(), &cam, std::slice::from_ref(&plan), &src)?;
    let plane = &rendered.first().ok_or_else(|| Error::Internal("nothing rendered".into()))?.plane;
    still::encode(plane, format, quality)
}
