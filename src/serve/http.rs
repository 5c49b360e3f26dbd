//! The HTTP side: `hyper` on the tokio runtime, and the checks every request passes before
//! a handler sees it, in this order:
//!
//! 1. `Host` must be the server's own address (`127.0.0.1:PORT`, `localhost:PORT`, the
//!    listening address): a page of another site that re-binds its name to 127.0.0.1 (DNS
//!    rebinding) gets 403.
//! 2. `Origin`, when sent, must be `http://` + such a host: other pages' scripts get 403.
//! 3. Every path but the page itself (`/`) needs the token, as `Authorization: Bearer` or
//!    `token=` (compared in constant time), else 401.
//! 4. Bodies are at most [`MAX_BODY`] bytes (413); headers must arrive within 5 s and a whole
//!    request within [`REQUEST_TIME`] (408 or a closed connection); at most
//!    [`MAX_CONNECTIONS`] connections at once.
//!
//! Nothing here opens a file: recordings are found by id in `library`, never by a path.

use super::api::{self, ApiError, Query, Reply, State};
use super::case;
use bytes::Bytes;
use http_body_util::{BodyExt, Full, Limited};
use hyper::{Method, Request, Response, StatusCode};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

/// Largest request body accepted.
pub(super) const MAX_BODY: usize = 256 * 1024;
/// Longest a request may take, reading and answering.
pub(super) const REQUEST_TIME: Duration = Duration::from_secs(60);
/// Connections served at once.
pub(super) const MAX_CONNECTIONS: usize = 64;

/// The page, its script and its style, built into the binary.
const PAGE: &str = include_str!("page/index.html");
const SCRIPT: &str = include_str!("page/app.js");
const STYLE: &str = include_str!("page/style.css");

/// What the checks need.
pub(super) struct Guard {
    /// The token.
    pub(super) token: String,
    /// `Host` values that are this server.
    pub(super) hosts: Vec<String>,
}

fn equal_time(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Percent-decodes a query component (`+` is a space); None when it is not valid UTF-8 or
/// has a bad escape or a NUL.
fn decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'%' => {
                let h = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
                out.push(u8::from_str_radix(h, 16).ok()?);
                i += 3;
            }
            b'+' => {
                out.push(b' ');
                i += 1;
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    if out.contains(&0) {
        return None;
    }
    String::from_utf8(out).ok()
}

/// The query's parameters, or the first one that does not decode.
fn query(q: Option<&str>) -> std::result::Result<Query, ApiError> {
    let mut m = HashMap::new();
    for part in q.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').unwrap_or((part, ""));
        let k =
            decode(k).ok_or_else(|| ApiError::bad("query", format!("\"{part}\""), "bad percent-encoding or NUL"))?;
        let v = decode(v).ok_or_else(|| ApiError::bad(&k, format!("\"{v}\""), "bad percent-encoding or NUL"))?;
        if m.insert(k.clone(), v).is_some() {
            return Err(ApiError::bad(&k, "repeated", "give each parameter once"));
        }
    }
    Ok(Query(m))
}

fn reply(status: u16, kind: &str, body: Vec<u8>, extra: &[(&'static str, String)]) -> Response<Full<Bytes>> {
    let mut r = Response::new(Full::new(Bytes::from(body)));
    *r.status_mut() = StatusCode::from_u16(status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let h = r.headers_mut();
    let mut set = |k: &'static str, v: &str| {
        if let Ok(v) = hyper::header::HeaderValue::from_str(v) {
            h.insert(k, v);
        }
    };
    set("content-type", kind);
    set("cache-control", "no-store");
    set("x-content-type-options", "nosniff");
    set("referrer-policy", "no-referrer");
    set("x-frame-options", "DENY");
    set("cross-origin-resource-policy", "same-origin");
    for (k, v) in extra {
        set(k, v);
    }
    r
}

fn error(e: ApiError) -> Response<Full<Bytes>> {
    reply(e.status, "application/json", json!({ "error": e.message }).to_string().into_bytes(), &[])
}

impl Guard {
    /// The first check a request fails, as its answer.
    fn refuse(&self, req: &Request<hyper::body::Incoming>, q: &Query) -> Option<ApiError> {
        let header = |n: &str| req.headers().get(n).and_then(|v| v.to_str().ok());
        let host = header("host").unwrap_or("");
        if !self.hosts.iter().any(|h| h.eq_ignore_ascii_case(host)) {
            return Some(ApiError {
                status: 403,
                message: format!("Host = \"{host}\": not this server (DNS rebinding?)"),
            });
        }
        if let Some(o) = req.headers().get("origin") {
            let o = o.to_str().unwrap_or("?");
            if !self.hosts.iter().any(|h| o.eq_ignore_ascii_case(&format!("http://{h}"))) {
                return Some(ApiError { status: 403, message: format!("Origin = \"{o}\": another site's page") });
            }
        }
        if req.uri().path() == "/" {
            return None;
        }
        let bearer = header("authorization").and_then(|v| v.strip_prefix("Bearer ")).map(str::trim);
        let given = bearer.or(q.0.get("token").map(String::as_str));
        match given {
            Some(t) if equal_time(t.as_bytes(), self.token.as_bytes()) => None,
            Some(_) => Some(ApiError { status: 401, message: "token = …: wrong token".into() }),
            None => Some(ApiError {
                status: 401,
                message: "token = missing: give Authorization: Bearer TOKEN or token= (printed at start)".into(),
            }),
        }
    }
}

async fn read_json(req: Request<hyper::body::Incoming>) -> std::result::Result<Value, ApiError> {
    let body = Limited::new(req.into_body(), MAX_BODY).collect().await.map_err(|e| {
        if e.downcast_ref::<http_body_util::LengthLimitError>().is_some() {
            ApiError { status: 413, message: format!("body = more than {MAX_BODY} bytes: too large") }
        } else {
            ApiError::bad("body", "unreadable", e)
        }
    })?;
    let bytes = body.to_bytes();
    serde_json::from_slice(&bytes).map_err(|e| ApiError::bad("body", "not JSON", e))
}

/// Answers one request.
pub(super) async fn handle(
    state: Arc<State>,
    guard: Arc<Guard>,
    req: Request<hyper::body::Incoming>,
) -> Response<Full<Bytes>> {
    let q = match query(req.uri().query()) {
        Ok(q) => q,
        Err(e) => return error(e),
    };
    if let Some(e) = guard.refuse(&req, &q) {
        return error(e);
    }
    let path = req.uri().path().to_string();
    let method = req.method().clone();
    if let Some(len) = req.headers().get("content-length").and_then(|v| v.to_str().ok()?.parse::<u64>().ok()) {
        if len > MAX_BODY as u64 {
            return error(ApiError { status: 413, message: format!("body = {len} bytes: more than {MAX_BODY}") });
        }
    }
    if method == Method::GET && path == "/" {
        let page = PAGE.replace("/*STYLE*/", STYLE).replace("/*SCRIPT*/", SCRIPT);
        return reply(200, "text/html; charset=utf-8", page.into_bytes(), &[(
            "content-security-policy",
            "default-src 'self'; img-src 'self' blob:; script-src 'unsafe-inline'; style-src 'unsafe-inline'; connect-src 'self'; frame-ancestors 'none'".into(),
        )]);
    }
    let body = match method {
        Method::POST => match read_json(req).await {
            Ok(v) => Some(v),
            Err(e) => return error(e),
        },
        Method::GET => None,
        _ => return error(ApiError { status: 405, message: format!("method = {method}: only GET and POST") }),
    };
    let job = move || -> api::Answer {
        match (path.as_str(), &body) {
            ("/api/cameras", None) => api::cameras(&state),
            ("/api/recordings", None) => api::recordings(&state, &q),
            ("/api/position", None) => api::position(&state, &q),
            ("/api/frame", None) => api::frame(&state, &q),
            ("/api/view", None) => api::view(&state, &q),
            ("/api/footprint", None) => api::footprint(&state, &q),
            ("/api/aim", None) => api::aim(&state, &q),
            ("/api/bookmarks", b) => case::bookmarks(&state.library.case, b.as_ref()),
            ("/api/measure", Some(b)) => api::measure_post(&state, b),
            ("/api/export", Some(b)) => case::export(&state, b),
            (p, _) if p.starts_with("/api/") => Err(ApiError::not_found(format!("no such endpoint: {method} {p}"))),
            (p, _) => Err(ApiError::not_found(format!("not found: {p}"))),
        }
    };
    match tokio::task::spawn_blocking(job).await {
        Ok(Ok(Reply::Json(v))) => reply(200, "application/json", v.to_string().into_bytes(), &[]),
        Ok(Ok(Reply::Image(kind, bytes, headers))) => reply(200, kind, bytes, &headers),
        Ok(Err(e)) => error(e),
        Err(_) => error(ApiError { status: 500, message: "the request's worker failed".into() }),
    }
}

/// Serves on `listener` until the process ends.
pub(super) async fn serve(listener: tokio::net::TcpListener, state: Arc<State>, guard: Arc<Guard>) {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    loop {
        let sock = match listener.accept().await {
            Ok((sock, _)) => sock,
            Err(e) => {
                tracing::warn!(error = %e, "serve: cannot accept a connection");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            drop(sock);
            continue;
        };
        let (state, guard) = (state.clone(), guard.clone());
        tokio::spawn(async move {
            let _slot = slot;
            let service =
                hyper::service::service_fn(move |req| {
                    let (state, guard) = (state.clone(), guard.clone());
                    async move {
                        let answer = tokio::time::timeout(REQUEST_TIME, handle(state, guard, req)).await;
                        Ok::<_, std::convert::Infallible>(answer.unwrap_or_else(|_| {
                            error(ApiError { status: 408, message: "request took too long".into() })
                        }))
                    }
                });
            let conn = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(Duration::from_secs(5))
                .max_buf_size(64 * 1024)
                .serve_connection(TokioIo::new(sock), service);
            let _ = tokio::time::timeout(Duration::from_secs(600), conn).await;
        });
    }
}
