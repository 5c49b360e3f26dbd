//! Re-creates an output from the recipe its record holds (the input file and its hash, the
//! camera and view exactly as given, the output format), for `verify --reproduce`.

use crate::config::{CameraSpec, OutputFormat, ViewSpec};
use crate::error::{Error, Result};
use crate::media::still;
use crate::pipeline::render_views;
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
        "input": { "path": super::ledger::absolute(input).to_string_lossy(), "sha256": input_sha256 },
        "camera": camera,
        "view": view,
        "format": format,
        "quality": quality,
    })
}

fn field<'a>(recipe: &'a Value, key: &str) -> Result<&'a Value> {
    recipe.get(key).ok_or_else(|| Error::param("recipe", key, "missing from the record"))
}

/// The bytes the recipe produces.
pub fn output_bytes(recipe: &Value) -> Result<Vec<u8>> {
    match recipe["op"].as_str() {
        Some("flatten-still") => {}
        other => return Err(Error::Unsupported(format!("unknown recipe {other:?}"))),
    }
    let input = field(recipe, "input")?;
    let path = Path::new(input["path"].as_str().unwrap_or(""));
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if Some(super::record::sha256_hex(&bytes).as_str()) != input["sha256"].as_str() {
        return Err(Error::Decode {
            path: path.to_path_buf(),
            reason: "input no longer matches its recorded SHA-256".into(),
        });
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
    let plane = &rendered.first().ok_or_else(|| Error::Unsupported("nothing rendered".into()))?.plane;
    still::encode(plane, format, quality)
}
