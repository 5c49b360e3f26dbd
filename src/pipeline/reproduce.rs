//! Recipes: how an output is made again from its input (the input file and its hash, the
//! camera and view exactly as given, the output format), written into each output record and
//! re-run for `verify --reproduce`. It lives in the pipeline, above `provenance`: the ledger's
//! verifier only receives it as a [`crate::provenance::Reproducer`] from the command that
//! wires the two together, and the recipe's types (`provenance::body::Recipe`) hold the camera
//! and view as JSON, which this module reads back as the configuration's types.
//!
//! A recipe's input is read only when it is a regular file (a hostile ledger may name a
//! device such as `/dev/zero`), and never past its size.

use crate::config::{CameraSpec, OutputFormat, ViewSpec};
use crate::error::{Error, Result};
use crate::media::still;
use crate::media::video::{frame_of_file, to_rgb, FrameTarget, VideoFrame};
use crate::pipeline::{flatten_video_frame, render_views};
use crate::provenance::body::{FrameRecipe, Recipe, RecipeInput, StillRecipe};
use crate::provenance::Sha256;
use crate::remap::LutCache;
use serde_json::Value;
use std::path::Path;

/// The camera as a recipe records it: as given, without its name, source and views.
pub fn camera_as_given(camera: &CameraSpec) -> Value {
    let mut c = camera.clone();
    c.view.clear();
    c.name = None;
    c.source = None;
    serde_json::to_value(c).unwrap_or_default()
}

/// The recipe of a still `flatten` output.
pub fn still_recipe(
    input: &Path,
    input_sha256: &str,
    camera: &CameraSpec,
    view: &ViewSpec,
    format: OutputFormat,
    quality: u8,
) -> Recipe {
    Recipe::FlattenStill(StillRecipe {
        input: RecipeInput::file(input, Some(input_sha256.into())),
        camera: serde_json::to_value(camera).unwrap_or_default(),
        view: serde_json::to_value(view).unwrap_or_default(),
        format: serde_json::to_value(format).unwrap_or_default(),
        quality: Value::from(quality),
    })
}

/// The recipe of one frame of a recording written as a PNG: the untouched frame (`view` None)
/// or one view of it, as `extract` and the workstation's exports write them.
pub fn frame_recipe(
    input: &Path,
    input_sha256: &str,
    frame: u64,
    camera: &CameraSpec,
    view: Option<&ViewSpec>,
) -> Recipe {
    Recipe::ExtractFrame(FrameRecipe {
        input: RecipeInput::file(input, Some(input_sha256.into())),
        frame: Some(frame),
        camera: camera_as_given(camera),
        view: view.map(|v| serde_json::to_value(v).unwrap_or_default()).unwrap_or(Value::Null),
        format: Value::from("png"),
        quality: Value::from(95),
    })
}

/// The bytes the recipe produces from its input, which is at `input` now: the verifier
/// resolves the recipe's recorded input as it resolves every recorded path (relative to the
/// ledger's folder, or under `--root`), so a moved case folder re-creates its outputs.
pub fn output_bytes(recipe: &Recipe, input: &Path) -> Result<Vec<u8>> {
    regular_file(input)?;
    match recipe {
        Recipe::FlattenStill(r) => still_output(r, input),
        Recipe::ExtractFrame(r) => {
            let frame = recorded_frame(r, input)?;
            let (camera, view, format, quality) = specs(&r.camera, &r.view, &r.format, &r.quality)?;
            match view {
                Some(view) => one_view(&frame, &camera, &view, format, quality),
                None => still::encode(&to_rgb(&frame.planes, frame.full_range)?, format, quality),
            }
        }
        Recipe::FlattenVideoFrame(r) => {
            let frame = recorded_frame(r, input)?;
            let (camera, view, format, quality) = specs(&r.camera, &r.view, &r.format, &r.quality)?;
            let view = view.ok_or_else(|| Error::param("recipe.view", "missing", "needed"))?;
            one_view(&frame, &camera, &view, format, quality)
        }
    }
}

/// A recipe's input must be a regular file: a device or a FIFO named by a hostile ledger is
/// never opened.
fn regular_file(input: &Path) -> Result<()> {
    let meta = std::fs::metadata(input).map_err(|e| Error::io(input, e))?;
    if !meta.is_file() {
        return Err(Error::decode(input.to_path_buf(), "not a regular file; a recipe's input must be one"));
    }
    Ok(())
}

/// The camera, the view (None for the untouched frame), the format and the quality a recipe
/// gives, as the configuration's types.
fn specs(
    camera: &Value,
    view: &Value,
    format: &Value,
    quality: &Value,
) -> Result<(CameraSpec, Option<ViewSpec>, OutputFormat, u8)> {
    let camera: CameraSpec =
        serde_json::from_value(camera.clone()).map_err(|e| Error::param("recipe.camera", "…", e.to_string()))?;
    let view = match view {
        Value::Null => None,
        v => Some(serde_json::from_value(v.clone()).map_err(|e| Error::param("recipe.view", "…", e.to_string()))?),
    };
    let format = format
        .as_str()
        .and_then(OutputFormat::parse)
        .ok_or_else(|| Error::param("recipe.format", format.clone(), "unknown"))?;
    let quality = quality.as_u64().unwrap_or(95).clamp(1, 100) as u8;
    Ok((camera, view, format, quality))
}

/// The recorded frame of a recorded video, checked against the input's hash when recorded.
fn recorded_frame(recipe: &FrameRecipe, path: &Path) -> Result<VideoFrame> {
    if let Some(sum) = &recipe.input.sha256 {
        let (got, _) = crate::provenance::record::sha256_file(path).map_err(|e| Error::io(path, e))?;
        if got != sum.as_str() {
            return Err(Error::decode(path.to_path_buf(), "input no longer matches its recorded SHA-256"));
        }
    }
    let index = recipe.frame.ok_or_else(|| Error::param("recipe.frame", "missing", "needed"))?;
    frame_of_file(path, FrameTarget::Index(index))
}

/// One view of a video frame, flattened as every route flattens it.
fn one_view(
    frame: &VideoFrame,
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

fn still_output(recipe: &StillRecipe, path: &Path) -> Result<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if recipe.input.sha256.as_ref() != Some(&Sha256::of(&bytes)) {
        return Err(Error::decode(path.to_path_buf(), "input no longer matches its recorded SHA-256"));
    }
    let src = still::decode(&bytes, path)?;
    let (camera, view, format, quality) = specs(&recipe.camera, &recipe.view, &recipe.format, &recipe.quality)?;
    let view = view.ok_or_else(|| Error::param("recipe.view", "missing", "needed"))?;
    let cam = camera.build(src.width, src.height)?;
    let plan = view.build(&cam, "view")?;
    let rendered = render_views(&LutCache::in_memory(), &cam, std::slice::from_ref(&plan), &src)?;
    let plane = &rendered.first().ok_or_else(|| Error::Internal("nothing rendered".into()))?.plane;
    still::encode(plane, format, quality)
}
