//! The case folder: exports with their ledger records (`ledger.jsonl`, signed when a key is
//! given), the renewed case report (`report.html`), bookmarks (`bookmarks.json`). Files go
//! under `exports/<recording>-<id>/` by the names `extract` gives them; a name the ledger
//! (or the disk) already has gets a `-2`, `-3`… suffix, so nothing recorded is overwritten.

use super::api::{self, Answer, ApiError, Located, Reply, State};
use crate::config::OutputFormat;
use crate::error::{Error, Result};
use crate::media::still;
use crate::media::video::FrameTarget;
use crate::pipeline::frames::frame_record;
use crate::pipeline::reproduce::frame_recipe;
use crate::provenance::body::{Extract, Output, Recipe};
use crate::provenance::{self, absolute, Ledger};
use crate::report;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The case ledger.
pub(super) fn ledger_path(case: &Path) -> PathBuf {
    case.join("ledger.jsonl")
}

/// The case report.
pub(super) fn report_path(case: &Path) -> PathBuf {
    case.join("report.html")
}

fn bookmarks_path(case: &Path) -> PathBuf {
    case.join("bookmarks.json")
}

/// The bookmarks saved in the case.
pub(super) fn read_bookmarks(case: &Path) -> Result<Value> {
    let p = bookmarks_path(case);
    match std::fs::read(&p) {
        Ok(b) => serde_json::from_slice(&b).map_err(|e| Error::decode(p, e.to_string())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(json!([])),
        Err(e) => Err(Error::io(&p, e)),
    }
}

/// `GET /api/bookmarks` (no body), `POST /api/bookmarks`.
pub(super) fn bookmarks(case: &Path, body: Option<&Value>) -> Answer {
    match body {
        None => Ok(Reply::Json(read_bookmarks(case)?)),
        Some(b) if b.get("delete").is_some() => Ok(Reply::Json(delete_bookmark(case, b)?)),
        Some(b) => Ok(Reply::Json(add_bookmark(case, b)?)),
    }
}

/// Adds a bookmark (`{"name","camera","recording","frame","view":{…},"note"}`) and answers the
/// list.
pub(super) fn add_bookmark(case: &Path, b: &Value) -> std::result::Result<Value, ApiError> {
    let text = |k: &str, max: usize| -> std::result::Result<String, ApiError> {
        match b.get(k) {
            Some(Value::String(s)) if s.chars().count() <= max && !s.contains('\0') => Ok(s.clone()),
            None | Some(Value::Null) if k == "note" => Ok(String::new()),
            v => Err(ApiError::bad(
                k,
                v.cloned().unwrap_or(Value::Null),
                format!("required text of at most {max} characters"),
            )),
        }
    };
    let frame = b
        .get("frame")
        .and_then(Value::as_u64)
        .ok_or_else(|| ApiError::bad("frame", b.get("frame").cloned().unwrap_or(Value::Null), "a frame number"))?;
    if let Some(v) = b.get("view").filter(|v| !v.is_null()) {
        api::view_from_json(v, "view")?;
    }
    let mark = json!({
        "name": text("name", 200)?, "camera": text("camera", 200)?, "recording": text("recording", 64)?,
        "frame": frame, "view": b.get("view").cloned().unwrap_or(Value::Null), "note": text("note", 4000)?,
    });
    let mut list = read_bookmarks(case)?;
    let arr =
        list.as_array_mut().ok_or_else(|| ApiError { status: 500, message: "bookmarks.json is not a list".into() })?;
    arr.push(mark);
    std::fs::create_dir_all(case).map_err(|e| Error::io(case, e))?;
    let bytes = serde_json::to_vec_pretty(&list).unwrap_or_default();
    still::write_atomic(&bookmarks_path(case), &bytes)?;
    Ok(list)
}

/// Deletes bookmark number `delete` (`{"delete": N, "name": "…"}`: the name must be the
/// bookmark's, so a list changed meanwhile does not lose another one) and answers the list.
pub(super) fn delete_bookmark(case: &Path, b: &Value) -> std::result::Result<Value, ApiError> {
    let at = b.get("delete").cloned().unwrap_or(Value::Null);
    let k = at.as_u64().ok_or_else(|| ApiError::bad("delete", &at, "a bookmark's number in the list"))? as usize;
    let name = b.get("name").and_then(Value::as_str).unwrap_or_default();
    let mut list = read_bookmarks(case)?;
    let arr =
        list.as_array_mut().ok_or_else(|| ApiError { status: 500, message: "bookmarks.json is not a list".into() })?;
    match arr.get(k) {
        Some(m) if m.get("name").and_then(Value::as_str) == Some(name) => {
            arr.remove(k);
        }
        Some(_) => {
            return Err(ApiError {
                status: 409,
                message: format!("bookmark {k} is not named {name:?} (the list changed): reload the list"),
            })
        }
        None => return Err(ApiError::not_found(format!("bookmark {k}"))),
    }
    let bytes = serde_json::to_vec_pretty(&list).unwrap_or_default();
    still::write_atomic(&bookmarks_path(case), &bytes)?;
    Ok(list)
}

/// A file name made of safe characters.
fn safe(name: &str) -> String {
    let s: String =
        name.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '_' }).take(80).collect();
    s.trim_start_matches('.').to_string()
}

/// `dir/stem.ext`, or `dir/stem-N.ext` when the ledger or the disk already has that name.
fn fresh(ledger: &Ledger, dir: &Path, stem: &str, ext: &str) -> PathBuf {
    let mut k = 1;
    loop {
        let name = if k == 1 { format!("{stem}.{ext}") } else { format!("{stem}-{k}.{ext}") };
        let p = dir.join(name);
        if !p.exists() && !ledger.records_output(&p) {
            return p;
        }
        k += 1;
    }
}

/// The recipe of an exported file: `extract`'s, so `verify --reproduce` re-creates it.
fn recipe(l: &Located, input_sha: &str, view: Option<&crate::config::ViewSpec>) -> Recipe {
    frame_recipe(&l.listed.path, input_sha, l.frame.index, &l.camera, view)
}

/// `POST /api/export`: the original frame, the views and the measurement into the case with
/// their records; the case report renewed; the case ledger verified (with reproduction).
pub(super) fn export(state: &State, b: &Value) -> Answer {
    let l = api::body_frame(state, b)?;
    let mut views = Vec::new();
    if let Some(vs) = b.get("views").filter(|v| !v.is_null()) {
        let list = vs.as_array().ok_or_else(|| ApiError::bad("views", vs, "expected a list of views"))?;
        for (k, v) in list.iter().enumerate() {
            let mut spec = api::view_from_json(v, &format!("views[{k}]"))?;
            let name = spec.name.clone().unwrap_or_else(|| format!("view{}", k + 1));
            let name = safe(&name);
            if name.is_empty()
                || views.iter().any(|(s, _): &(crate::config::ViewSpec, _)| s.name.as_deref() == Some(&name))
            {
                return Err(ApiError::bad(
                    &format!("views[{k}].name"),
                    v.get("name").cloned().unwrap_or(Value::Null),
                    "needs a distinct name",
                ));
            }
            spec.name = Some(name);
            let (rgb, _) = api::render(state, &l, &spec, false)?;
            views.push((spec, rgb));
        }
    }
    let note = match b.get("note") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) if s.len() <= 4000 => Some(s.clone()),
        Some(v) => return Err(ApiError::bad("note", v, "text of at most 4000 bytes")),
    };
    let case = state.library.case.clone();
    let image_name = |p: &Path| json!(p.strip_prefix(&case).unwrap_or(p));
    let measured = match b.get("measurement").filter(|v| !v.is_null()) {
        Some(m) => Some((api::measure_job(m)?, m.clone())),
        None => None,
    };
    let original = state.original_png(&l)?;
    let _one = state.exporting.lock().map_err(|_| ApiError { status: 500, message: "export lock".into() })?;
    let dir = case.join("exports").join(format!("{}-{}", safe(&l.listed.name), &l.listed.id[..8]));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let ledger_file = ledger_path(&case);
    let (mut ledger, _) = Ledger::open(&ledger_file, state.key.clone())?;
    let mut files = Vec::new();
    let nnnnnn = format!("{:06}", l.frame.index);
    let f = &l.frame;
    let (_, input_sha) = ledger.record_input(&l.listed.path, "serve export")?;
    ledger.append(frame_record(f))?;
    ledger.append(Extract {
        at: serde_json::to_value(FrameTarget::Index(f.index)).unwrap_or_default(),
        frame: f.index,
        camera: l.camera.name.clone(),
        config: absolute(&state.config_path).to_string_lossy().into_owned(),
        command: Some("serve".into()),
        note: Some(note),
    })?;
    let orig_path = fresh(&ledger, &dir, &format!("frame_{nnnnnn}_original"), "png");
    let untouched = Output {
        frame: Some(f.index),
        frame_sha256: Some(f.sha256().into()),
        recipe: Some(recipe(&l, &input_sha, None)),
        ..Output::of_view("original")
    };
    ledger.publish(&orig_path, &original, untouched)?;
    files.push(json!({ "path": image_name(&orig_path), "view": "original", "sha256": provenance::record::sha256_hex(&original) }));
    let camera = l.camera.build(f.width(), f.height())?;
    let mut view_files = Vec::new();
    for (spec, rgb) in &views {
        let name = spec.name.clone().unwrap_or_default();
        let path = fresh(&ledger, &dir, &format!("frame_{nnnnnn}_{name}"), "png");
        let bytes = still::encode(rgb, OutputFormat::Png, 95)?;
        let plan = spec.build(&camera, &name)?;
        let body = Output {
            frame: Some(f.index),
            camera: Some(serde_json::to_value(camera).unwrap_or_default()),
            plan: Some(serde_json::to_value(&plan).unwrap_or_default()),
            recipe: Some(recipe(&l, &input_sha, Some(spec))),
            ..Output::of_view(name.clone())
        };
        ledger.publish(&path, &bytes, body)?;
        files
            .push(json!({ "path": image_name(&path), "view": name, "sha256": provenance::record::sha256_hex(&bytes) }));
        view_files.push((name, path));
    }
    let mut measurement = Value::Null;
    if let Some((job, _)) = measured {
        // The clicked picture: the named view when the clicks were on a view, else the frame.
        let on_view = job.view.as_ref().and_then(|v| v.name.clone());
        let clicked = match &on_view {
            Some(n) => view_files.iter().find(|(v, _)| v == n).map(|(_, p)| p.clone()).unwrap_or(orig_path.clone()),
            None => orig_path.clone(),
        };
        let m = api::measure_on(state, &l, job, image_name(&clicked))?;
        let pic = crate::measure::annotate(&m.image, &m.camera, &m.req, &m.result)?;
        let bytes = still::encode(&pic, OutputFormat::Png, 92)?;
        let pic_path = fresh(&ledger, &dir, &format!("frame_{nnnnnn}_measurement"), "png");
        ledger.publish(&pic_path, &bytes, Output::of_view("measurement annotation"))?;
        files.push(json!({ "path": image_name(&pic_path), "view": "measurement annotation", "sha256": provenance::record::sha256_hex(&bytes) }));
        let doc = serde_json::to_vec_pretty(&m.json).unwrap_or_default();
        let json_path = fresh(&ledger, &dir, &format!("frame_{nnnnnn}_measurement"), "json");
        ledger.publish(&json_path, &doc, Output::of_view("measurement"))?;
        files.push(json!({ "path": image_name(&json_path), "view": "measurement", "sha256": provenance::record::sha256_hex(&doc) }));
        let on = crate::measure::Clicked {
            image: absolute(&clicked).to_string_lossy().into_owned(),
            config: Some(absolute(&state.config_path).to_string_lossy().into_owned()),
            config_camera: l.camera.name.as_deref(),
        };
        let mut record = crate::measure::record(on, &m.camera, m.model.as_ref(), &m.req, &m.result);
        record.view = Some(m.view.as_ref().map(|v| serde_json::to_value(v).unwrap_or_default()).unwrap_or_default());
        ledger.append(record)?;
        measurement = m.json;
    }
    ledger.close()?;
    let trusted: Vec<_> = state.key.iter().map(|k| k.verifying_key()).collect();
    let opts = provenance::Options { trusted: trusted.clone(), ..provenance::Options::default() };
    let reproduce = crate::pipeline::reproduce::output_bytes;
    let verification = match provenance::verify(&ledger_file, &opts, Some(&reproduce)) {
        Ok(r) => json!({ "ok": true, "records": r.records, "files": r.files, "reproduced": r.reproduced,
            "signatures": r.signatures, "signing_keys": r.signing_keys,
            "summary": format!("{} records, {} files re-hashed, {} outputs re-created bit for bit, {}",
                r.records, r.files, r.reproduced,
                if trusted.is_empty() { "integrity only (no key)".to_string() } else { format!("{} signatures verified", r.signatures) }) }),
        Err(e) => json!({ "ok": false, "error": e.to_string() }),
    };
    let fingerprints =
        trusted.iter().map(|k| (provenance::keys::fingerprint(k), "--signing-key".to_string())).collect();
    let report_file = report_path(&case);
    let written = report::write(&report::Request {
        ledger: &ledger_file,
        output: &report_file,
        fields: report::CaseFields { title: Some("flat360 serve: case exports".into()), ..Default::default() },
        verify: opts,
        trusted: fingerprints,
        reproducer: None,
        strict: false,
        verify_args: String::new(),
    })?;
    Ok(Reply::Json(json!({
        "files": files, "ledger": image_name(&ledger_file), "report": image_name(&written.report),
        "report_verified": written.verified, "report_headline": written.headline,
        "verification": verification, "measurement": measurement, "frame": f.index,
    })))
}
