//! The JSON/PNG API of SPEC §9 and what the page needs besides (positions, footprints,
//! aiming, previews, bookmarks). Every handler is blocking work (decoding, rendering,
//! writing) run off the runtime's threads; it answers a [`Reply`] or an [`ApiError`] whose
//! status and one-line message name the parameter and value.

use super::frames::Frames;
use super::library::{Library, Listed};
use crate::config::{CameraSpec, OutputFormat, ViewPlan, ViewSpec};
use crate::error::Error;
use crate::geometry::{deg, Camera, Hit, Projection};
use crate::measure::{self, Click, Reference, Request as MeasureRequest};
use crate::media::still;
use crate::media::video::{FrameTarget, Recording, VideoFrame};
use crate::pipeline::video::yuv_luts;
use crate::pipeline::{flatten_video_frame, preview_video_frame};
use crate::remap::{Interp, LutCache, Plane};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Tables built for looked-at views before the cache of them starts again empty (memory stays
/// bounded however long the examiner drags).
const LOOK_TABLES: u64 = 96;

/// An original frame's PNG, by recording id and frame index.
type Encoded = ((String, u64), Arc<Vec<u8>>);

/// What the server knows and keeps.
pub(super) struct State {
    /// Cameras and recordings.
    pub(super) library: Library,
    /// Decoded frames around the playhead.
    pub(super) frames: Frames,
    /// Remap tables of the views looked at.
    luts: Mutex<Arc<LutCache>>,
    /// The configuration file (for the records).
    pub(super) config_path: PathBuf,
    /// Signs the case ledger's checkpoints.
    pub(super) key: Option<crate::provenance::keys::LedgerKey>,
    /// One export at a time.
    pub(super) exporting: Mutex<()>,
    /// The last original frame encoded (PNG bytes), by recording and index.
    originals: Mutex<Option<Encoded>>,
}

/// An answer.
pub(super) enum Reply {
    /// JSON, 200.
    Json(Value),
    /// An image: content type and bytes, extra headers.
    Image(&'static str, Vec<u8>, Vec<(&'static str, String)>),
}

/// A refused or failed request.
#[derive(Debug)]
pub(super) struct ApiError {
    /// HTTP status.
    pub(super) status: u16,
    /// One line naming the parameter and value.
    pub(super) message: String,
}

impl ApiError {
    /// 400 naming a parameter.
    pub(super) fn bad(field: &str, value: impl std::fmt::Display, why: impl std::fmt::Display) -> ApiError {
        ApiError { status: 400, message: format!("{field} = {value}: {why}") }
    }

    /// 404.
    pub(super) fn not_found(what: impl Into<String>) -> ApiError {
        ApiError { status: 404, message: what.into() }
    }
}

impl From<Error> for ApiError {
    fn from(e: Error) -> ApiError {
        let status = match &e {
            Error::Parameter { field, reason, .. }
                if (field == "camera" && reason.starts_with("no such"))
                    || (field == "recording" && reason.starts_with("no such")) =>
            {
                404
            }
            Error::Parameter { .. } | Error::Config { .. } | Error::Unsupported(..) => 400,
            Error::Decode { .. } => 422,
            _ => 500,
        };
        ApiError { status, message: e.to_string().replace('\n', " ") }
    }
}

/// Result of a handler.
pub(super) type Answer = std::result::Result<Reply, ApiError>;

/// A request's query parameters, decoded.
pub(super) struct Query(pub(super) HashMap<String, String>);

impl Query {
    /// A required parameter.
    pub(super) fn need(&self, name: &str) -> std::result::Result<&str, ApiError> {
        self.0.get(name).map(String::as_str).ok_or_else(|| ApiError::bad(name, "missing", "required"))
    }

    /// An optional number.
    pub(super) fn number(&self, name: &str) -> std::result::Result<Option<f64>, ApiError> {
        match self.0.get(name) {
            None => Ok(None),
            Some(t) => match t.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v)),
                _ => Err(ApiError::bad(name, format!("\"{t}\""), "not a number")),
            },
        }
    }
}

/// `WxH` or `[W,H]`-like text.
fn size_of(field: &str, t: &str) -> std::result::Result<[u32; 2], ApiError> {
    let (w, h) =
        t.split_once(['x', 'X', ',']).ok_or_else(|| ApiError::bad(field, format!("\"{t}\""), "expected WxH"))?;
    match (w.trim().parse::<u32>(), h.trim().parse::<u32>()) {
        (Ok(w), Ok(h)) if (2..=8192).contains(&w) && (2..=8192).contains(&h) => Ok([w, h]),
        _ => Err(ApiError::bad(field, format!("\"{t}\""), "expected WxH, each 2..=8192")),
    }
}

fn at_of(t: &str) -> std::result::Result<FrameTarget, ApiError> {
    t.parse::<FrameTarget>().map_err(|e| ApiError::bad("at", format!("\"{t}\""), e))
}

/// A view from JSON (`{"type","azimuth","elevation","roll","hfov","size":[W,H],"interp","antialias","name"}`).
pub(super) fn view_from_json(v: &Value, field: &str) -> std::result::Result<ViewSpec, ApiError> {
    let Some(o) = v.as_object() else { return Err(ApiError::bad(field, v, "expected an object")) };
    let allowed = ["name", "type", "azimuth", "elevation", "roll", "hfov", "size", "interp", "antialias"];
    if let Some(k) = o.keys().find(|k| !allowed.contains(&k.as_str())) {
        return Err(ApiError::bad(&format!("{field}.{k}"), &o[k], format!("unknown (known: {})", allowed.join(", "))));
    }
    let mut spec = ViewSpec::default();
    let num = |k: &str| -> std::result::Result<Option<f64>, ApiError> {
        match o.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(x) => x
                .as_f64()
                .filter(|f| f.is_finite())
                .map(Some)
                .ok_or_else(|| ApiError::bad(&format!("{field}.{k}"), x, "not a number")),
        }
    };
    spec.azimuth = num("azimuth")?;
    spec.elevation = num("elevation")?;
    spec.roll = num("roll")?;
    spec.hfov = num("hfov")?;
    let text = |k: &str| o.get(k).and_then(Value::as_str);
    if let Some(n) = o.get("name") {
        let s = n.as_str().ok_or_else(|| ApiError::bad(&format!("{field}.name"), n, "expected text"))?;
        spec.name = Some(s.to_string());
    }
    if let Some(t) = text("type") {
        spec.kind =
            Some(t.parse().map_err(|e: String| ApiError::bad(&format!("{field}.type"), format!("\"{t}\""), e))?);
    }
    if let Some(t) = text("interp") {
        spec.interp =
            Some(t.parse::<Interp>().map_err(|e| ApiError::bad(&format!("{field}.interp"), format!("\"{t}\""), e))?);
    }
    if let Some(t) = text("antialias") {
        spec.antialias =
            Some(t.parse().map_err(|e: String| ApiError::bad(&format!("{field}.antialias"), format!("\"{t}\""), e))?);
    }
    match o.get("size") {
        None | Some(Value::Null) => {}
        Some(Value::String(s)) => spec.size = Some(size_of(&format!("{field}.size"), s)?),
        Some(Value::Array(a)) if a.len() == 2 => {
            let t = format!("{}x{}", a[0], a[1]);
            spec.size = Some(size_of(&format!("{field}.size"), &t)?);
        }
        Some(x) => return Err(ApiError::bad(&format!("{field}.size"), x, "expected [W,H]")),
    }
    Ok(spec)
}

/// A view from query parameters.
fn view_from_query(q: &Query) -> std::result::Result<ViewSpec, ApiError> {
    let mut o = serde_json::Map::new();
    for k in ["azimuth", "elevation", "roll", "hfov"] {
        if let Some(v) = q.number(k)? {
            o.insert(k.into(), json!(v));
        }
    }
    for k in ["type", "interp", "antialias", "size"] {
        if let Some(v) = q.0.get(k) {
            o.insert(k.into(), json!(v));
        }
    }
    view_from_json(&Value::Object(o), "view").map_err(|e| ApiError { message: e.message.replacen("view.", "", 1), ..e })
}

/// The frame a request names, with its recording.
pub(super) struct Located {
    /// The camera's spec.
    pub(super) camera: CameraSpec,
    /// The listed recording.
    pub(super) listed: Listed,
    /// Its scan.
    pub(super) recording: Arc<Recording>,
    /// The decoded frame.
    pub(super) frame: Arc<VideoFrame>,
    /// It was in memory.
    pub(super) cached: bool,
    /// Dropped with the request: the decoding run waits for it (see `frames`).
    _answering: Option<std::sync::mpsc::SyncSender<()>>,
}

impl State {
    /// The state of a server over `library`.
    pub(super) fn new(
        library: Library,
        config_path: PathBuf,
        key: Option<crate::provenance::keys::LedgerKey>,
    ) -> State {
        State {
            library,
            frames: Frames::default(),
            luts: Mutex::new(Arc::new(LutCache::in_memory())),
            config_path,
            key,
            exporting: Mutex::new(()),
            originals: Mutex::new(None),
        }
    }

    /// The table cache for looked-at views (a fresh one once it holds many).
    pub(super) fn luts(&self) -> Arc<LutCache> {
        let Ok(mut g) = self.luts.lock() else { return Arc::new(LutCache::in_memory()) };
        if g.counts().built >= LOOK_TABLES {
            *g = Arc::new(LutCache::in_memory());
        }
        g.clone()
    }

    /// Finds the recording and decodes the frame.
    pub(super) fn locate(&self, camera: &str, recording: &str, at: &str) -> std::result::Result<Located, ApiError> {
        let spec = self.library.camera(camera)?.clone();
        let listed = self.library.find(camera, recording)?;
        let target = at_of(at)?;
        let rec = self.library.scan(&listed)?;
        let index = rec.index_of(target).map_err(|e| match e {
            Error::Parameter { reason, .. } => ApiError::bad("at", format!("\"{at}\""), reason),
            other => other.into(),
        })?;
        let got = self.frames.get(&listed.id, &rec, index)?;
        Ok(Located {
            camera: spec,
            listed,
            recording: rec,
            frame: got.frame,
            cached: got.cached,
            _answering: got.answering,
        })
    }

    fn located(&self, q: &Query) -> std::result::Result<Located, ApiError> {
        self.locate(q.need("camera")?, q.need("recording")?, q.need("at")?)
    }

    /// The PNG of the original frame, as `extract` writes it (the last one kept encoded).
    pub(super) fn original_png(&self, l: &Located) -> std::result::Result<Arc<Vec<u8>>, ApiError> {
        let key = (l.listed.id.clone(), l.frame.index);
        if let Ok(g) = self.originals.lock() {
            if let Some((k, b)) = g.as_ref() {
                if *k == key {
                    return Ok(b.clone());
                }
            }
        }
        let rgb = crate::media::video::to_rgb(&l.frame.planes, l.frame.full_range)?;
        let bytes = Arc::new(still::encode(&rgb, OutputFormat::Png, 95)?);
        if let Ok(mut g) = self.originals.lock() {
            *g = Some((key, bytes.clone()));
        }
        Ok(bytes)
    }
}

/// The input camera of a located frame.
fn input_camera(l: &Located) -> std::result::Result<Camera, ApiError> {
    Ok(l.camera.build(l.frame.width(), l.frame.height())?)
}

fn plan_of(spec: &ViewSpec, camera: &Camera) -> std::result::Result<ViewPlan, ApiError> {
    spec.build(camera, "view").map_err(|e| match e {
        Error::Parameter { field, value, reason } => ApiError::bad(&field, value, reason),
        other => other.into(),
    })
}

/// Renders one view of a located frame as every route does; `preview` makes it half size,
/// bilinear, without antialiasing and from a preview table (for dragging; never exported).
pub(super) fn render(
    state: &State,
    l: &Located,
    spec: &ViewSpec,
    preview: bool,
) -> std::result::Result<(Plane, ViewPlan), ApiError> {
    let camera = input_camera(l)?;
    let mut plan = plan_of(spec, &camera)?;
    if preview {
        let (w, h) = (plan.camera.width, plan.camera.height);
        let even = |x: u32| ((x / 2).max(2) + 1) & !1;
        let mut s = spec.clone();
        s.size = Some([even(w), even(h)]);
        s.interp = Some(Interp::Bilinear);
        // No antialiasing pyramid of the whole frame for a preview: it would cost more than
        // the preview saves.
        s.antialias = Some(crate::remap::Antialias::Off);
        plan = plan_of(&s, &camera)?;
        return Ok((preview_video_frame(&camera, &plan, &l.frame)?, plan));
    }
    let cache = state.luts();
    let mut views = flatten_video_frame(&cache, &camera, std::slice::from_ref(&plan), &l.frame)?;
    let v = views.pop().ok_or_else(|| ApiError { status: 500, message: "nothing rendered".into() })?;
    Ok((v.rgb, plan))
}

fn frame_headers(l: &Located) -> Vec<(&'static str, String)> {
    vec![
        ("x-frame-index", l.frame.index.to_string()),
        ("x-frame-pts", l.frame.pts.map(|p| p.to_string()).unwrap_or_default()),
        ("x-frame-time", format!("{:.6}", l.frame.time)),
        ("x-frame-cached", l.cached.to_string()),
    ]
}

/// `GET /api/cameras`.
pub(super) fn cameras(state: &State) -> Answer {
    let list: Vec<Value> = state
        .library
        .config
        .camera
        .iter()
        .map(|c| {
            json!({
                "name": c.name,
                "projection": c.projection_kind().name(),
                "views": c.view.iter().map(|v| json!({
                    "name": v.name, "type": v.kind().name(), "azimuth": v.azimuth.unwrap_or(0.0),
                    "elevation": v.elevation.unwrap_or(0.0), "roll": v.roll.unwrap_or(0.0), "hfov": v.hfov, "size": v.size,
                    "interp": v.interp.map(|i| i.to_string()),
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    Ok(Reply::Json(Value::Array(list)))
}

/// `GET /api/recordings?camera=C`.
pub(super) fn recordings(state: &State, q: &Query) -> Answer {
    let camera = q.need("camera")?;
    let mut out = Vec::new();
    for r in state.library.recordings(camera)? {
        let (frames, duration, start, rate, size, error) = match state.library.scan(&r) {
            Ok(s) => (
                json!(s.frames()),
                json!(s.duration()),
                json!(s.start_time),
                json!(s.frame_rate().map(|(n, d)| n as f64 / d as f64)),
                json!([s.size.0, s.size.1]),
                Value::Null,
            ),
            Err(e) => (Value::Null, Value::Null, Value::Null, Value::Null, Value::Null, json!(e.to_string())),
        };
        out.push(json!({ "id": r.id, "name": r.name, "frames": frames, "duration": duration, "start_time": start,
            "origin": r.origin, "frame_rate": rate, "size": size, "error": error }));
    }
    Ok(Reply::Json(Value::Array(out)))
}

/// `GET /api/position`: where a frame is (index, pts, time, the recorder's wall clock).
pub(super) fn position(state: &State, q: &Query) -> Answer {
    let l = state.located(q)?;
    let wall = l.recording.start_time.as_deref().and_then(|s| super::library::wall_clock(s, l.frame.time));
    let key = l.recording.keyframe_before(l.frame.index);
    Ok(Reply::Json(json!({
        "index": l.frame.index, "pts": l.frame.pts, "time": l.frame.time,
        "time_base": format!("{}/{}", l.frame.time_base.0, l.frame.time_base.1),
        "at": FrameTarget::Seconds(l.frame.time).to_string(),
        "wall_clock": wall, "start_time": l.recording.start_time, "keyframe": key,
        "frames": l.recording.frames(), "width": l.frame.width(), "height": l.frame.height(),
        "sha256": l.frame.sha256(), "cached": l.cached,
    })))
}

/// `GET /api/frame`: the decoded frame as `extract` writes it (PNG), or with `max=W` a
/// smaller JPEG for the page.
pub(super) fn frame(state: &State, q: &Query) -> Answer {
    let l = state.located(q)?;
    let headers = frame_headers(&l);
    match q.number("max")? {
        None => Ok(Reply::Image("image/png", state.original_png(&l)?.as_ref().clone(), headers)),
        Some(m) => {
            // Shrunk in YUV (luma and chroma planes on their own, then converted): a picture
            // to look at, a tenth of the work of converting the whole frame first.
            let [y, u, v] = &l.frame.planes;
            let even = |x: u32| (x & !1).max(2);
            let w = even((m.clamp(64.0, 8192.0) as u32).min(y.width));
            let h = even(((y.height as u64 * w as u64) / y.width.max(1) as u64) as u32);
            let (cw, ch) = (w / 2, h / 2);
            let (ys, (us, vs)) =
                rayon::join(|| y.shrink(w, h), || rayon::join(|| u.shrink(cw, ch), || v.shrink(cw, ch)));
            let rgb = crate::media::video::to_rgb(&[ys, us, vs], l.frame.full_range)?;
            Ok(Reply::Image("image/jpeg", still::encode(&rgb, OutputFormat::Jpeg, 85)?, headers))
        }
    }
}

/// `GET /api/view`: PNG of a view (as `extract` writes it), or with `quality=preview` a
/// half-size bilinear JPEG.
pub(super) fn view(state: &State, q: &Query) -> Answer {
    let spec = view_from_query(q)?;
    let preview = match q.0.get("quality").map(String::as_str) {
        None | Some("full") => false,
        Some("preview") => true,
        Some(o) => return Err(ApiError::bad("quality", format!("\"{o}\""), "expected full or preview")),
    };
    // A seek decodes for a while: the view's tables (which depend on the frame's size only,
    // declared by the recording) are built meanwhile into the cache `render` takes them from.
    let l = std::thread::scope(|s| {
        if !preview {
            if let Ok(plan) = camera_of_recording(state, q).and_then(|c| Ok((plan_of(&spec, &c)?, c))) {
                let cache = state.luts();
                s.spawn(move || drop(yuv_luts(&cache, &plan.1, &plan.0)));
            }
        }
        state.located(q)
    })?;
    let (rgb, _) = render(state, &l, &spec, preview)?;
    let headers = frame_headers(&l);
    match preview {
        true => Ok(Reply::Image("image/jpeg", still::encode(&rgb, OutputFormat::Jpeg, 85)?, headers)),
        false => Ok(Reply::Image("image/png", still::encode(&rgb, OutputFormat::Png, 95)?, headers)),
    }
}

/// The input camera of a recording without decoding a frame (its declared size).
fn camera_of_recording(state: &State, q: &Query) -> std::result::Result<Camera, ApiError> {
    let spec = state.library.camera(q.need("camera")?)?.clone();
    let listed = state.library.find(q.need("camera")?, q.need("recording")?)?;
    let rec = state.library.scan(&listed)?;
    Ok(spec.build(rec.size.0.max(2), rec.size.1.max(2))?)
}

/// `GET /api/footprint`: the view's border as seen in the source frame (polylines of source
/// pixels; a break where the border leaves the lens).
pub(super) fn footprint(state: &State, q: &Query) -> Answer {
    let spec = view_from_query(q)?;
    let camera = camera_of_recording(state, q)?;
    let plan = plan_of(&spec, &camera)?;
    let (w, h) = (plan.camera.width as f64, plan.camera.height as f64);
    let n = 24;
    let mut border = Vec::new();
    for k in 0..n {
        border.push((w * k as f64 / n as f64, 0.0));
    }
    for k in 0..n {
        border.push((w, h * k as f64 / n as f64));
    }
    for k in 0..n {
        border.push((w - w * k as f64 / n as f64, h));
    }
    for k in 0..=n {
        border.push((0.0, h - h * k as f64 / n as f64));
    }
    // A dual fisheye's border is drawn in each lens that sees it (both, in the overlap).
    let seen_by: Vec<Camera> = match camera.projection {
        Projection::DualFisheye(lenses) => lenses
            .iter()
            .map(|l| Camera {
                projection: Projection::Fisheye(l.lens),
                rotation: camera.rotation.mul(&l.rotation),
                ..camera
            })
            .collect(),
        _ => vec![camera],
    };
    let mut lines: Vec<Vec<[f64; 2]>> = Vec::new();
    for lens in &seen_by {
        lines.push(Vec::new());
        let mut last: Option<[f64; 2]> = None;
        for &(u, v) in &border {
            let hit = plan.camera.direction(u, v).map(|d| lens.locate(d));
            let p = match hit {
                Some(Hit::One(a, b)) => Some([a, b]),
                Some(Hit::Blend { first, .. }) => Some([first.0, first.1]),
                _ => None,
            };
            // A jump across an equirect seam also breaks the line.
            let jump = matches!((last, p), (Some(a), Some(b)) if (a[0] - b[0]).abs() > camera.width as f64 / 2.0);
            match p {
                Some(p) if !jump => lines.last_mut().map(|l| l.push(p)).unwrap_or(()),
                Some(p) => lines.push(vec![p]),
                None => lines.push(Vec::new()),
            }
            last = p;
        }
    }
    lines.retain(|l| l.len() > 1);
    let centre = plan.camera.direction(w / 2.0, h / 2.0).map(|d| camera.locate(d)).and_then(|h| match h {
        Hit::One(a, b) => Some([a, b]),
        Hit::Blend { first, .. } => Some([first.0, first.1]),
        Hit::Miss => None,
    });
    Ok(Reply::Json(json!({ "width": camera.width, "height": camera.height, "lines": lines, "centre": centre })))
}

/// `GET /api/aim?u&v` (a source pixel) or `GET /api/aim?u&v&azimuth…` with `on=view`: the
/// direction seen there, as the azimuth and elevation to aim a view at.
pub(super) fn aim(state: &State, q: &Query) -> Answer {
    let u = q.number("u")?.ok_or_else(|| ApiError::bad("u", "missing", "required"))?;
    let v = q.number("v")?.ok_or_else(|| ApiError::bad("v", "missing", "required"))?;
    let camera = camera_of_recording(state, q)?;
    let d = match q.0.get("on").map(String::as_str) {
        Some("view") => {
            let plan = plan_of(&view_from_query(q)?, &camera)?;
            plan.camera.direction(u, v)
        }
        _ => camera.direction(u, v),
    };
    let d = d.ok_or_else(|| ApiError::bad("u,v", format!("{u},{v}"), "outside the lens: nothing is seen there"))?;
    let (a, e) = d.angles();
    Ok(Reply::Json(json!({ "azimuth": deg(a), "elevation": deg(e) })))
}

fn pair(v: &Value, field: &str) -> std::result::Result<Click, ApiError> {
    match v.as_array().map(|a| a.iter().map(Value::as_f64).collect::<Vec<_>>()).as_deref() {
        Some([Some(u), Some(w)]) if u.is_finite() && w.is_finite() => Ok(Click { u: *u, v: *w }),
        _ => Err(ApiError::bad(field, v, "expected [u, v]")),
    }
}

/// A measurement request: the clicks, the reference, and on which picture they were made.
pub(super) struct MeasureJob {
    /// The request for `measure`.
    pub(super) req: MeasureRequest,
    /// The view the clicks are on, or None for the source frame.
    pub(super) view: Option<ViewSpec>,
}

/// Reads the clicks and reference of a `/api/measure` body (or an export's `measurement`).
pub(super) fn measure_job(b: &Value) -> std::result::Result<MeasureJob, ApiError> {
    let num = |k: &str| {
        b.get(k)
            .filter(|v| !v.is_null())
            .map(|v| v.as_f64().filter(|f| f.is_finite()).ok_or_else(|| ApiError::bad(k, v, "not a number")))
            .transpose()
    };
    let feet = pair(b.get("feet").unwrap_or(&Value::Null), "feet")?;
    let head = pair(b.get("head").unwrap_or(&Value::Null), "head")?;
    let sigma = num("reference_sigma")?.unwrap_or(0.0);
    let reference = match (num("camera_height")?, num("reference_height")?, num("tripod_spacing")?) {
        (Some(h), None, None) => {
            Reference::CameraHeight { height: h, sigma: num("camera_height_sigma")?.unwrap_or(sigma) }
        }
        (None, Some(h), None) => Reference::Object {
            base: pair(b.get("reference_base").unwrap_or(&Value::Null), "reference_base")?,
            top: pair(b.get("reference_top").unwrap_or(&Value::Null), "reference_top")?,
            height: h,
            sigma,
        },
        (None, None, Some(s)) => Reference::Tripod {
            spacing: s,
            sigma,
            foot: pair(b.get("tripod_foot").unwrap_or(&Value::Null), "tripod_foot")?,
        },
        (None, None, None) => {
            return Err(ApiError::bad(
                "reference",
                "missing",
                "give camera_height, or reference_base, reference_top and reference_height",
            ))
        }
        _ => return Err(ApiError::bad("reference", "several", "give exactly one reference")),
    };
    let mut verticals = Vec::new();
    if let Some(vs) = b.get("verticals").filter(|v| !v.is_null()) {
        let list = vs.as_array().ok_or_else(|| ApiError::bad("verticals", vs, "expected [[u1,v1,u2,v2], …]"))?;
        for (k, s) in list.iter().enumerate() {
            match s.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect::<Vec<_>>()).as_deref() {
                Some([a, b2, c, d]) => verticals.push((Click { u: *a, v: *b2 }, Click { u: *c, v: *d })),
                _ => return Err(ApiError::bad(&format!("verticals[{k}]"), s, "expected [u1, v1, u2, v2]")),
            }
        }
    }
    let click_sigma = num("click_sigma")?.unwrap_or(1.0);
    let view = match b.get("view") {
        None | Some(Value::Null) => None,
        Some(v) => Some(view_from_json(v, "view")?),
    };
    Ok(MeasureJob { req: MeasureRequest { feet, head, reference, verticals, click_sigma }, view })
}

/// A measurement made: its JSON (as `measure --json`), the picture it was made on and its
/// camera.
pub(super) struct Measured {
    /// The `measure --json` document.
    pub(super) json: Value,
    /// The result.
    pub(super) result: measure::Measurement,
    /// The clicked picture (RGB).
    pub(super) image: Plane,
    /// Its camera.
    pub(super) camera: Camera,
    /// The camera model with uncertainties (source frame), or None (a view).
    pub(super) model: Option<CameraSpec>,
    /// The request.
    pub(super) req: MeasureRequest,
    /// The view clicked on.
    pub(super) view: Option<ViewSpec>,
}

/// Measures on a located frame, as `measure --json` does on the same picture.
pub(super) fn measure_on(
    state: &State,
    l: &Located,
    job: MeasureJob,
    image_name: Value,
) -> std::result::Result<Measured, ApiError> {
    let (w, h) = (l.frame.width(), l.frame.height());
    match &job.view {
        None => {
            let mut spec = l.camera.clone();
            spec.view.clear();
            spec.source = None;
            let camera = spec.with_defaults(w, h).build(w, h)?;
            let m = measure::measure_with_model(&spec, w, h, &job.req)?;
            let json = measure::json_document(image_name, Some(&spec), &job.req, &m);
            let image = crate::media::video::to_rgb(&l.frame.planes, l.frame.full_range)?;
            Ok(Measured { json, result: m, image, camera, model: Some(spec), req: job.req, view: None })
        }
        Some(v) => {
            let (image, plan) = render(state, l, v, false)?;
            // The view as `measure --view …` rebuilds it from its options alone.
            let mut spec = v.clone();
            spec.size = Some([plan.camera.width, plan.camera.height]);
            let dummy = CameraSpec::default().build(plan.camera.width.max(2), plan.camera.height.max(1))?;
            let camera = plan_of(&spec, &dummy)?.camera;
            let m = measure::measure(&camera, &job.req)?;
            let json = measure::json_document(image_name, None, &job.req, &m);
            Ok(Measured { json, result: m, image, camera, model: None, req: job.req, view: Some(spec) })
        }
    }
}

/// Reads a JSON body's `camera`, `recording` and `at`.
pub(super) fn body_frame(state: &State, b: &Value) -> std::result::Result<Located, ApiError> {
    let text = |k: &str| {
        b.get(k)
            .and_then(|v| match v {
                Value::String(s) => Some(s.clone()),
                Value::Number(n) if k == "at" => Some(n.to_string()),
                _ => None,
            })
            .ok_or_else(|| ApiError::bad(k, b.get(k).cloned().unwrap_or(Value::Null), "required (text)"))
    };
    state.locate(&text("camera")?, &text("recording")?, &text("at")?)
}

/// `POST /api/measure`.
pub(super) fn measure_post(state: &State, b: &Value) -> Answer {
    let job = measure_job(b)?;
    let l = body_frame(state, b)?;
    let name = json!(format!("{}#frame:{}", l.listed.name, l.frame.index));
    Ok(Reply::Json(measure_on(state, &l, job, name)?.json))
}
