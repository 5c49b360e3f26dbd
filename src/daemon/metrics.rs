//! The daemon's Prometheus endpoint (`GET /metrics` on a loopback address) and the status
//! file read by `flat360 status`. The endpoint is served by `hyper` with a header-read
//! deadline, a whole-connection deadline and a cap on open connections; an accept error
//! (out of file descriptors, say) is logged and the loop carries on, so a flood of idle
//! connections can delay a scrape but never stop the endpoint.
//!
//! Metrics are rendered from the live counters at each request; nothing here blocks a
//! runtime thread on the disk (the status file is written on a blocking thread).

use crate::cluster::Cluster;
use crate::config::Config;
use crate::pipeline::video::Stats;
use crate::remap::CacheCounts;
use bytes::Bytes;
use http_body_util::Full;
use hyper::{Method, Request, Response, StatusCode};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The status file beside the outputs, read by `flat360 status`.
pub fn status_path(cfg: &Config) -> PathBuf {
    let dir = cfg.daemon.output_dir.clone().unwrap_or_else(|| PathBuf::from("flat360-out"));
    // Instances of a cluster share the output folder: each has its own status file.
    match cfg.cluster.as_ref().and_then(|c| crate::cluster::Settings::new(c, None).ok()) {
        Some(s) => dir.join(format!(".flat360-status.{}.json", s.instance)),
        None => dir.join(".flat360-status.json"),
    }
}

/// The running cameras' counters, by name.
pub type Cameras = Arc<Mutex<BTreeMap<String, Arc<Stats>>>>;

/// Limits of the metrics endpoint.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Connections served at once; more are closed at once.
    pub max_connections: usize,
    /// Time a client has to send its request's headers.
    pub header_timeout: Duration,
    /// Time a whole connection may take.
    pub connection_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_connections: 64,
            header_timeout: Duration::from_secs(2),
            connection_timeout: Duration::from_secs(10),
        }
    }
}

/// The Prometheus text for `cameras` and the table cache.
pub fn render(cameras: &BTreeMap<String, Arc<Stats>>, cache: CacheCounts) -> String {
    let mut out = String::new();
    out.push_str("# HELP flat360_lut_cache_total remap table requests by where the table came from\n# TYPE flat360_lut_cache_total counter\n");
    for (origin, v) in [("memory", cache.memory), ("disk", cache.disk), ("built", cache.built)] {
        out.push_str(&format!("flat360_lut_cache_total{{origin=\"{origin}\"}} {v}\n"));
    }
    type Pick = fn(&Stats) -> u64;
    let now = std::time::Instant::now();
    let metrics: [(&str, &str, Pick); 6] = [
        ("flat360_frames_in_total", "frames decoded", |s| s.frames_in.load(Ordering::Relaxed)),
        ("flat360_frames_out_total", "frames flattened into their views", |s| s.frames_out.load(Ordering::Relaxed)),
        ("flat360_dropped_total", "frames dropped behind a live source", |s| s.dropped.load(Ordering::Relaxed)),
        ("flat360_outputs_total", "outputs written", |s| s.outputs.load(Ordering::Relaxed)),
        ("flat360_errors_total", "failed files and stream gaps", |s| s.errors.load(Ordering::Relaxed)),
        ("flat360_out_of_space_total", "pauses because the disk was full (the work is tried again)", |s| {
            s.out_of_space.load(Ordering::Relaxed)
        }),
    ];
    for (metric, help, pick) in metrics {
        out.push_str(&format!("# HELP {metric} {help}\n# TYPE {metric} counter\n"));
        for (name, stats) in cameras {
            out.push_str(&format!("{metric}{{camera=\"{name}\"}} {}\n", pick(stats)));
        }
    }
    let lag = "from a frame's arrival (a live stream's clock) or decoding (a recording) until its views are on their way to the writers";
    let gauges: [(&str, String); 2] = [
        ("flat360_lag_ms", format!("lag of the last frame, ms: {lag}")),
        ("flat360_lag_p99_ms", format!("99th percentile of the lag over the last minute's frames, ms: {lag}")),
    ];
    for (k, (metric, help)) in gauges.iter().enumerate() {
        out.push_str(&format!("# HELP {metric} {help}\n# TYPE {metric} gauge\n"));
        for (name, stats) in cameras {
            let v = if k == 0 { stats.lag.last_ms() } else { stats.lag.p99_ms(now) };
            out.push_str(&format!("{metric}{{camera=\"{name}\"}} {v}\n"));
        }
    }
    out.push_str(&format!(
        "# HELP flat360_lag_seconds lag of every frame, s: {lag}\n# TYPE flat360_lag_seconds histogram\n"
    ));
    for (name, stats) in cameras {
        let h = stats.lag.histogram();
        for (bound, n) in &h.cumulative {
            let le = if *bound == u64::MAX { "+Inf".to_string() } else { format!("{}", *bound as f64 / 1000.0) };
            out.push_str(&format!("flat360_lag_seconds_bucket{{camera=\"{name}\",le=\"{le}\"}} {n}\n"));
        }
        out.push_str(&format!("flat360_lag_seconds_sum{{camera=\"{name}\"}} {}\n", h.sum_ms as f64 / 1000.0));
        out.push_str(&format!("flat360_lag_seconds_count{{camera=\"{name}\"}} {}\n", h.count));
    }
    out
}

/// The Prometheus text of this instance's part in a cluster (`[cluster]`), labelled with its
/// name: the jobs it took and how they ended, whether it reaches NATS now, the stream cameras
/// it owns and its checkpoints still waiting to be witnessed.
pub fn render_cluster(cl: &Cluster) -> String {
    let c = &cl.counters;
    let metrics: [(&str, &str, &AtomicU64); 9] = [
        ("flat360_cluster_jobs_taken_total", "jobs taken from the queue", &c.jobs_taken),
        (
            "flat360_cluster_jobs_redelivered_total",
            "jobs taken that had been delivered before (an instance died, was cut off or put them back)",
            &c.jobs_redelivered,
        ),
        ("flat360_cluster_jobs_finished_total", "recordings flattened and recorded processed here", &c.jobs_finished),
        ("flat360_cluster_jobs_failed_total", "recordings recorded failed here", &c.jobs_failed),
        ("flat360_cluster_duplicates_total", "recordings recorded here as duplicates by content", &c.duplicates),
        (
            "flat360_cluster_takeovers_total",
            "claims taken over from an instance that stopped renewing them",
            &c.takeovers,
        ),
        (
            "flat360_cluster_jobs_put_back_total",
            "jobs put back (content busy elsewhere, a stop, an error)",
            &c.put_back,
        ),
        ("flat360_cluster_leases_owned", "stream cameras this instance owns now", &c.leases_owned),
        ("flat360_cluster_witness_pending", "checkpoints not yet published to the witness stream", &c.witness_pending),
    ];
    let instance = &cl.settings.instance;
    let mut out = String::new();
    for (metric, help, v) in metrics {
        let kind = if metric.ends_with("_total") { "counter" } else { "gauge" };
        out.push_str(&format!("# HELP {metric} {help}\n# TYPE {metric} {kind}\n"));
        out.push_str(&format!("{metric}{{instance=\"{instance}\"}} {}\n", v.load(Ordering::Relaxed)));
    }
    let up = u8::from(cl.connected());
    out.push_str("# HELP flat360_cluster_nats_connected 1 when this instance's connection to NATS is up\n");
    out.push_str("# TYPE flat360_cluster_nats_connected gauge\n");
    out.push_str(&format!("flat360_cluster_nats_connected{{instance=\"{instance}\"}} {up}\n"));
    out
}

/// The status document of `flat360 status`.
pub fn status(cameras: &BTreeMap<String, Arc<Stats>>, cache: CacheCounts) -> serde_json::Value {
    let cams: serde_json::Map<String, serde_json::Value> = cameras
        .iter()
        .map(|(n, s)| {
            let v = serde_json::json!({
                "frames_in": s.frames_in.load(Ordering::Relaxed), "frames_out": s.frames_out.load(Ordering::Relaxed),
                "dropped": s.dropped.load(Ordering::Relaxed), "outputs": s.outputs.load(Ordering::Relaxed),
                "errors": s.errors.load(Ordering::Relaxed), "lag_ms": s.lag.last_ms(),
                "lag_p99_ms": s.lag.p99_ms(std::time::Instant::now()),
                "out_of_space": s.out_of_space.load(Ordering::Relaxed),
            });
            (n.clone(), v)
        })
        .collect();
    serde_json::json!({ "pid": std::process::id(), "time": crate::provenance::time::now(), "cameras": cams,
                        "lut_cache": { "memory": cache.memory, "disk": cache.disk, "built": cache.built } })
}

/// Serves `GET /metrics` on `listener` with `body()` until the runtime ends.
pub async fn serve(listener: tokio::net::TcpListener, body: Arc<dyn Fn() -> String + Send + Sync>, limits: Limits) {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let slots = Arc::new(tokio::sync::Semaphore::new(limits.max_connections));
    loop {
        let sock = match listener.accept().await {
            Ok((sock, _)) => sock,
            Err(e) => {
                // EMFILE and friends: wait for descriptors to come back, keep accepting.
                tracing::warn!(error = %e, "metrics endpoint: cannot accept a connection");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            drop(sock);
            continue;
        };
        let body = body.clone();
        tokio::spawn(async move {
            let _slot = slot;
            let service = hyper::service::service_fn(move |req: Request<hyper::body::Incoming>| {
                let resp = respond(&req, &*body);
                async move { Ok::<_, std::convert::Infallible>(resp) }
            });
            let conn = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(limits.header_timeout)
                .keep_alive(false)
                .serve_connection(TokioIo::new(sock), service);
            let _ = tokio::time::timeout(limits.connection_timeout, conn).await;
        });
    }
}

fn respond(req: &Request<hyper::body::Incoming>, body: &(dyn Fn() -> String + Send + Sync)) -> Response<Full<Bytes>> {
    let (status, text, kind) = match (req.method(), req.uri().path()) {
        (&Method::GET, "/metrics") => (StatusCode::OK, body(), "text/plain; version=0.0.4"),
        (&Method::GET, _) => (StatusCode::NOT_FOUND, "not found: the metrics are at /metrics\n".into(), "text/plain"),
        _ => (StatusCode::METHOD_NOT_ALLOWED, "only GET\n".into(), "text/plain"),
    };
    let mut resp = Response::new(Full::new(Bytes::from(text)));
    *resp.status_mut() = status;
    if let Ok(v) = hyper::header::HeaderValue::from_str(kind) {
        resp.headers_mut().insert(hyper::header::CONTENT_TYPE, v);
    }
    resp
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    fn get(port: u16, path: &str) -> String {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        s.write_all(format!("GET {path} HTTP/1.0\r\n\r\n").as_bytes()).unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        out
    }

    #[test]
    fn serves_metrics_only_at_its_path_and_survives_idle_connections() {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
        let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
        let port = listener.local_addr().unwrap().port();
        let limits = Limits {
            max_connections: 8,
            header_timeout: Duration::from_millis(300),
            connection_timeout: Duration::from_secs(2),
        };
        rt.spawn(serve(listener, Arc::new(|| "flat360_up 1\n".to_string()), limits));
        assert!(get(port, "/metrics").contains("flat360_up 1"));
        assert!(get(port, "/other").starts_with("HTTP/1.0 404"), "{}", get(port, "/other"));
        // Idle connections well past the cap: they are timed out or closed, and the endpoint answers again.
        let idle: Vec<_> = (0..50).map(|_| std::net::TcpStream::connect(("127.0.0.1", port)).unwrap()).collect();
        std::thread::sleep(Duration::from_millis(600));
        assert!(get(port, "/metrics").contains("flat360_up 1"));
        drop(idle);
    }
}
