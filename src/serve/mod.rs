//! `flat360 serve`: the examiner's workstation (SPEC §9) — a page on loopback to pick a
//! camera and a recording, scrub to a frame, look around in it as with a virtual PTZ camera,
//! click to aim, bookmark, measure and export evidence into a case folder. Every picture is
//! rendered by flat360's engine on the server, the same way `extract` renders it
//! ([`crate::pipeline::flatten_video_frame`]), so what the examiner sees is what is exported.
//!
//! In one direction, bottom up: `library` (cameras, recordings found by id, never by a
//! request's path), `frames` (decoded frames around the playhead), `api` (the handlers),
//! `case` (exports, ledger, report, bookmarks), `http` (hyper, the token, Host/Origin checks,
//! limits); this file starts it.

mod api;
mod case;
mod frames;
mod http;
mod library;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::provenance::keys;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

/// How to serve.
#[derive(Debug, Clone)]
pub struct Options {
    /// The configuration (cameras and their watch folders).
    pub config: PathBuf,
    /// Where to listen (port 0: a free port).
    pub listen: SocketAddr,
    /// The case folder (exports, ledger, report, bookmarks).
    pub case: PathBuf,
    /// Signs the case ledger's checkpoints.
    pub signing_key: Option<PathBuf>,
}

/// A fresh token of 256 random bits, in hex.
fn token() -> Result<String> {
    let mut b = [0u8; 32];
    getrandom::getrandom(&mut b)
        .map_err(|e| Error::system("randomness for the token", std::io::Error::other(e.to_string())))?;
    Ok(hex::encode(b))
}

/// Runs the server until the process is stopped; the first line on stdout is its address.
pub fn run(o: Options) -> Result<()> {
    let config = Config::load(&o.config)?;
    let key = o.signing_key.as_deref().map(keys::read_signing).transpose()?;
    std::fs::create_dir_all(&o.case).map_err(|e| Error::io(&o.case, e))?;
    let case = std::fs::canonicalize(&o.case).map_err(|e| Error::io(&o.case, e))?;
    let state = Arc::new(api::State::new(library::Library::new(config, case), o.config.clone(), key));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(8)
        .enable_all()
        .build()
        .map_err(|e| Error::system("the tokio runtime", e))?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(o.listen)
            .await
            .map_err(|e| Error::param("--listen", o.listen, e.to_string()))?;
        let addr = listener.local_addr().map_err(|e| Error::system("the listening address", e))?;
        let port = addr.port();
        let mut hosts = vec![format!("127.0.0.1:{port}"), format!("localhost:{port}"), addr.to_string()];
        if addr.ip().is_unspecified() || addr.ip().is_loopback() {
            hosts.push(format!("[::1]:{port}"));
        }
        let shown = if addr.ip().is_unspecified() || addr.ip().is_loopback() {
            format!("127.0.0.1:{port}")
        } else {
            addr.to_string()
        };
        let guard = Arc::new(http::Guard { token: token()?, hosts });
        {
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "flat360 serve: http://{shown}/?token={}", guard.token);
            let _ = out.flush();
        }
        if !addr.ip().is_loopback() {
            tracing::warn!(%addr, "serve listens beyond loopback: anyone who can reach it and has the token can read the recordings");
        }
        http::serve(listener, state, guard).await;
        Ok(())
    })
}
