//! Several flat360 instances sharing cameras and archives through NATS JetStream (the
//! `[cluster]` table): recordings as jobs of a work-queue stream taken through one durable pull
//! consumer per camera, a key-value claim per content SHA-256 so that each recording is
//! flattened once across the cluster, leases on stream cameras, and every instance's ledger
//! checkpoints published to a stream that witnesses them. The daemon calls the blocking API
//! below from its camera threads; the cluster's own small `tokio` runtime talks to NATS, every
//! call with a deadline, so an unreachable server makes new jobs wait and never hangs a loop.
//!
//! `check` is the cluster-wide cross-check of `flat360 verify --cluster`.
//!
//! Credentials (user name and password, token, credentials file) go to the client only: logs,
//! errors and the ledger see the URLs with their user information replaced by `***`.

pub mod check;
mod claims;
mod jobs;
pub mod leases;
pub mod witness;

pub use claims::{Claim, Held};
pub use jobs::{Delivery, Job};

use crate::config::{redact_userinfo, ClusterSpec};
use crate::error::{Error, Result};
use async_nats::jetstream::{self, kv, stream};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::Mutex;
use std::time::Duration;

/// How long one call to NATS may take before it counts as unreachable.
const DEADLINE: Duration = Duration::from_secs(5);

/// The longest wait between two attempts to reconnect to NATS.
const RECONNECT_MAX: Duration = Duration::from_secs(5);

/// How long publications of the same job identity are collapsed into one.
const DEDUP_WINDOW: Duration = Duration::from_secs(120);

/// The settings of a cluster instance, resolved from `[cluster]`.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The server URLs, with credentials if written in them (for the client only).
    pub urls: Vec<String>,
    /// Prefix of streams and buckets.
    pub name: String,
    /// This instance.
    pub instance: String,
    /// The shared ledger folder.
    pub ledger_dir: PathBuf,
    /// A job with no acknowledgement for this long is delivered again.
    pub ack_wait: Duration,
    /// Attempts before a recording is recorded as failed.
    pub max_deliver: u32,
    /// A stream camera's lease.
    pub lease: Duration,
    spec: ClusterSpec,
}

impl Settings {
    /// Resolves `[cluster]`; `instance` (from the command line) overrides the configured name.
    pub fn new(spec: &ClusterSpec, instance: Option<&str>) -> Result<Settings> {
        let instance = match instance.map(str::to_string).or_else(|| spec.instance.clone()) {
            Some(i) => i,
            None => host_name()?,
        };
        if instance.is_empty()
            || instance.len() > 64
            || !instance.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
        {
            return Err(Error::param(
                "cluster.instance",
                format!("\"{instance}\""),
                "1 to 64 letters, digits, '-' or '_'",
            ));
        }
        Ok(Settings {
            urls: spec.nats.as_ref().map(|n| n.list()).unwrap_or_default(),
            name: spec.name.clone().unwrap_or_else(|| "flat360".into()),
            instance,
            ledger_dir: spec.ledger_dir.clone().unwrap_or_else(|| PathBuf::from("ledger")),
            ack_wait: Duration::from_secs_f64(spec.ack_wait_seconds.unwrap_or(30.0)),
            max_deliver: spec.max_deliver.unwrap_or(3),
            lease: Duration::from_secs_f64(spec.lease_seconds.unwrap_or(6.0)),
            spec: spec.clone(),
        })
    }

    /// This instance's ledger: `ledger_dir/<instance>.jsonl`.
    pub fn ledger_path(&self) -> PathBuf {
        self.ledger_dir.join(format!("{}.jsonl", self.instance))
    }

    /// How long an instance back from an outage of NATS waits before it takes a stream
    /// camera whose lease is gone: the owner, which streamed on, may reconnect up to
    /// `RECONNECT_MAX` later than this instance and its renewal may take one call's deadline;
    /// then it makes its lease again within one renewal period (a lease time).
    pub fn outage_grace(&self) -> Duration {
        self.lease + RECONNECT_MAX + DEADLINE
    }

    /// The server URLs as logs and the ledger may show them.
    pub fn shown_urls(&self) -> String {
        self.urls.iter().map(|u| redact_userinfo(u)).collect::<Vec<_>>().join(",")
    }

    fn jobs_stream(&self) -> String {
        format!("{}_JOBS", self.name)
    }

    fn checkpoints_stream(&self) -> String {
        format!("{}_CHECKPOINTS", self.name)
    }

    fn job_subject(&self, camera: &str) -> String {
        format!("{}.jobs.{}", self.name, token(camera))
    }

    fn checkpoint_subject(&self, instance: &str) -> String {
        format!("{}.checkpoints.{}", self.name, token(instance))
    }
}

/// A name as one subject token (camera and instance names are already letters, digits, `-`
/// and `_`; anything else becomes `_`).
fn token(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

fn host_name() -> Result<String> {
    let raw = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map_err(|e| Error::system("the host name (set cluster.instance)", e))?;
    let name: String = raw.trim().split('.').next().unwrap_or_default().into();
    Ok(token(&name))
}

/// Milliseconds since the Unix epoch.
pub fn unix_ms_now() -> u64 {
    unix_ms()
}

/// A ledger time stamp (`YYYY-MM-DDTHH:MM:SS.mmmZ`) as milliseconds since the Unix epoch.
pub fn parse_time_ms(t: &str) -> Option<u64> {
    let b = t.as_bytes();
    if b.len() != 24 {
        return None;
    }
    let n = |r: std::ops::Range<usize>| t.get(r).and_then(|s| s.parse::<i64>().ok());
    let (y, mo, d) = (n(0..4)?, n(5..7)?, n(8..10)?);
    let (h, mi, s, ms) = (n(11..13)?, n(14..16)?, n(17..19)?, n(20..23)?);
    // Days from the civil date (Howard Hinnant's algorithm).
    let y2 = if mo <= 2 { y - 1 } else { y };
    let era = y2.div_euclid(400);
    let yoe = y2 - era * 400;
    let doy = (153 * (mo + if mo > 2 { -3 } else { 9 }) + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    u64::try_from(((days * 24 + h) * 60 + mi) * 60 * 1000 + s * 1000 + ms).ok()
}

fn unix_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

/// What this instance did in the cluster since it started, for its metrics endpoint. The
/// folder loops, the stream loops and the witness publisher count here; the cluster module
/// counts the jobs it hands out.
#[derive(Debug, Default)]
pub struct Counters {
    /// Jobs taken from the queue.
    pub jobs_taken: AtomicU64,
    /// Of those, jobs that had been delivered before (to an instance that died, was cut off,
    /// or put them back).
    pub jobs_redelivered: AtomicU64,
    /// Recordings this instance flattened and recorded `processed`.
    pub jobs_finished: AtomicU64,
    /// Recordings this instance recorded `failed`.
    pub jobs_failed: AtomicU64,
    /// Recordings this instance recorded as a `duplicate` by content.
    pub duplicates: AtomicU64,
    /// Claims taken over from an instance that stopped renewing them.
    pub takeovers: AtomicU64,
    /// Jobs put back (their content busy elsewhere, a stop, an error).
    pub put_back: AtomicU64,
    /// Stream cameras this instance owns now.
    pub leases_owned: AtomicU64,
    /// Checkpoints of this instance's ledger not yet published to the witness stream.
    pub witness_pending: AtomicU64,
}

/// What is set up on the server once it is reachable.
struct Handles {
    jobs: stream::Stream,
    checkpoints: stream::Stream,
    claims: kv::Store,
    leases: kv::Store,
    instances: kv::Store,
}

/// A connection to the cluster's NATS server, for blocking callers.
pub struct Cluster {
    /// The resolved settings.
    pub settings: Settings,
    rt: tokio::runtime::Runtime,
    client: async_nats::Client,
    js: jetstream::Context,
    handles: Mutex<Option<std::sync::Arc<Handles>>>,
    consumers: Mutex<HashMap<String, jetstream::consumer::PullConsumer>>,
    /// What this instance did (its metrics).
    pub counters: Counters,
}

/// Whether `e` is a call to NATS that got no answer in time (the server unreachable, or a
/// link cut that the connection has not noticed yet), rather than an answer refusing it.
pub fn unanswered(e: &Error) -> bool {
    matches!(e, Error::System { source, .. } if source.kind() == std::io::ErrorKind::TimedOut)
}

/// A NATS failure as this crate's error (the server and its URL named, no credential).
fn nats_err(settings: &Settings, what: &str, e: impl std::fmt::Display) -> Error {
    Error::system(format!("NATS {} ({what})", settings.shown_urls()), std::io::Error::other(e.to_string()))
}

impl Cluster {
    /// Connects (in the background: a server that is down now is retried with backoff, and
    /// calls fail with an error until it is up).
    pub fn connect(settings: Settings) -> Result<Cluster> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("cluster")
            .enable_all()
            .build()
            .map_err(|e| Error::system("the cluster's async runtime", e))?;
        let mut addrs = Vec::new();
        for u in &settings.urls {
            let a: async_nats::ServerAddr = u
                .parse()
                .map_err(|_| Error::param("cluster.nats", format!("\"{}\"", redact_userinfo(u)), "not a URL"))?;
            addrs.push(a);
        }
        let spec = &settings.spec;
        let mut opts = async_nats::ConnectOptions::new()
            .name(format!("flat360 {}", settings.instance))
            .retry_on_initial_connect()
            .connection_timeout(Duration::from_secs(3))
            .reconnect_delay_callback(|attempts| {
                // 100 ms doubling to 5 s, with jitter: instances that lost the server together
                // do not come back in step.
                let base = 100u64.saturating_mul(1 << attempts.min(6) as u64).min(RECONNECT_MAX.as_millis() as u64);
                Duration::from_millis(base / 2 + (unix_ms() % (base / 2 + 1)))
            })
            .max_reconnects(None);
        if let Some(u) = &spec.username {
            opts = opts.user_and_password(u.clone(), spec.password.clone().unwrap_or_default());
        }
        if let Some(t) = &spec.token {
            opts = opts.token(t.clone());
        }
        if let Some(c) = &spec.credentials {
            let text = std::fs::read_to_string(c).map_err(|e| Error::io(c, e))?;
            opts = opts
                .credentials(&text)
                .map_err(|_| Error::param("cluster.credentials", c.display(), "not a NATS credentials file"))?;
        }
        let client = rt.block_on(opts.connect(addrs)).map_err(|e| nats_err(&settings, "connect", e))?;
        // The JetStream context starts its acknowledgement task on the runtime.
        let js = {
            let _inside = rt.enter();
            jetstream::new(client.clone())
        };
        Ok(Cluster {
            settings,
            rt,
            client,
            js,
            handles: Mutex::new(None),
            consumers: Mutex::new(HashMap::new()),
            counters: Counters::default(),
        })
    }

    /// Whether the connection to the server is up now.
    pub fn connected(&self) -> bool {
        self.client.connection_state() == async_nats::connection::State::Connected
    }

    /// Runs `fut` on the cluster's runtime with the deadline.
    fn call<T, E: std::fmt::Display>(
        &self,
        what: &str,
        fut: impl std::future::Future<Output = std::result::Result<T, E>>,
    ) -> Result<T> {
        match self.rt.block_on(async move { tokio::time::timeout(DEADLINE, fut).await }) {
            Ok(Ok(v)) => Ok(v),
            Ok(Err(e)) => Err(nats_err(&self.settings, what, e)),
            Err(_) => Err(Error::system(
                format!("NATS {} ({what})", self.settings.shown_urls()),
                std::io::Error::new(std::io::ErrorKind::TimedOut, "no answer in time"),
            )),
        }
    }

    /// Publishes `payload` on `subject` with `Nats-Msg-Id: msg_id` (the server drops a second
    /// message with the same id) and waits for the stream's acknowledgement.
    fn publish_once(&self, what: &str, subject: String, msg_id: &str, payload: bytes::Bytes) -> Result<()> {
        let mut headers = async_nats::HeaderMap::new();
        headers.insert("Nats-Msg-Id", msg_id);
        let js = self.js.clone();
        self.call(what, async move {
            js.publish_with_headers(subject, headers, payload)
                .await
                .map_err(|e| e.to_string())?
                .await
                .map_err(|e| e.to_string())
        })?;
        Ok(())
    }

    /// The streams and buckets, made on first use (idempotent on the server: every instance
    /// asks for the same).
    fn handles(&self) -> Result<std::sync::Arc<Handles>> {
        if let Some(h) = self.handles.lock().ok().and_then(|h| h.clone()) {
            return Ok(h);
        }
        let s = &self.settings;
        let js = self.js.clone();
        let (jobs_cfg, cp_cfg) = (
            stream::Config {
                name: s.jobs_stream(),
                subjects: vec![format!("{}.jobs.>", s.name)],
                retention: stream::RetentionPolicy::WorkQueue,
                storage: stream::StorageType::File,
                duplicate_window: DEDUP_WINDOW,
                ..Default::default()
            },
            stream::Config {
                name: s.checkpoints_stream(),
                subjects: vec![format!("{}.checkpoints.>", s.name)],
                retention: stream::RetentionPolicy::Limits,
                storage: stream::StorageType::File,
                duplicate_window: DEDUP_WINDOW,
                ..Default::default()
            },
        );
        let bucket = |name: String, max_age: Duration| kv::Config {
            bucket: name,
            history: 1,
            max_age,
            storage: stream::StorageType::File,
            ..Default::default()
        };
        let (claims_cfg, leases_cfg, inst_cfg) = (
            bucket(format!("{}_claims", s.name), Duration::ZERO),
            bucket(format!("{}_leases", s.name), s.lease),
            bucket(format!("{}_instances", s.name), Duration::from_secs(60)),
        );
        let h = self.call("set up streams and buckets", async move {
            let jobs = js.get_or_create_stream(jobs_cfg).await.map_err(|e| e.to_string())?;
            let checkpoints = js.get_or_create_stream(cp_cfg).await.map_err(|e| e.to_string())?;
            let mut stores = Vec::new();
            for cfg in [claims_cfg, leases_cfg, inst_cfg] {
                let store = match js.get_key_value(cfg.bucket.clone()).await {
                    Ok(kv) => kv,
                    Err(_) => js.create_key_value(cfg).await.map_err(|e| e.to_string())?,
                };
                stores.push(store);
            }
            let instances = stores.pop().ok_or("no bucket")?;
            let leases = stores.pop().ok_or("no bucket")?;
            let claims = stores.pop().ok_or("no bucket")?;
            Ok::<_, String>(Handles { jobs, checkpoints, claims, leases, instances })
        })?;
        let h = std::sync::Arc::new(h);
        if let Ok(mut slot) = self.handles.lock() {
            *slot = Some(h.clone());
        }
        Ok(h)
    }

    /// Announces this instance (for `status --cluster`); the entry expires a minute after the
    /// last announcement.
    pub fn announce(&self, doc: serde_json::Value) -> Result<()> {
        let h = self.handles()?;
        let key = token(&self.settings.instance);
        let body = bytes::Bytes::from(doc.to_string());
        self.call("announce", async move { h.instances.put(key, body).await })?;
        Ok(())
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        if tokio::runtime::Handle::try_current().is_ok() {
            return;
        }
        let client = self.client.clone();
        let _ = self.rt.block_on(async move { tokio::time::timeout(Duration::from_secs(2), client.flush()).await });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use std::path::Path;

    fn parse(cluster: &str) -> crate::error::Result<Config> {
        Config::parse(&format!("[daemon]\noutput_dir = \"/tmp/o\"\n[cluster]\n{cluster}"), Path::new("c.toml"))
    }

    #[test]
    fn cluster_settings_are_checked_and_credentials_never_shown() {
        let e = parse("nats = \"http://u:secret@h:4222\"\nledger_dir = \"/l\"").unwrap_err().to_string();
        assert!(e.contains("cluster.nats") && !e.contains("secret"), "{e}");
        let e = parse("nats = \"nats://h:4222\"").unwrap_err().to_string();
        assert!(e.contains("cluster.ledger_dir"), "{e}");
        let e = parse("nats = \"nats://h:4222\"\nledger_dir = \"/l\"\ninstance = \"a b\"").unwrap_err().to_string();
        assert!(e.contains("cluster.instance") && e.contains("a b"), "{e}");
        let e = parse("nats = \"nats://h:4222\"\nledger_dir = \"/l\"\nack_wait_seconds = 0").unwrap_err().to_string();
        assert!(e.contains("cluster.ack_wait_seconds"), "{e}");
        let cfg =
            parse("nats = [\"nats://u:secret@h1:4222\", \"nats://h2:4222\"]\nledger_dir = \"/l\"\ninstance = \"n7\"")
                .unwrap();
        let s = Settings::new(cfg.cluster.as_ref().unwrap(), None).unwrap();
        assert_eq!(s.ledger_path(), Path::new("/l/n7.jsonl"));
        assert_eq!(s.shown_urls(), "nats://***@h1:4222,nats://h2:4222");
        assert_eq!((s.name.as_str(), s.max_deliver), ("flat360", 3));
        // Without [cluster] nothing changes.
        let plain = Config::parse("[daemon]\noutput_dir = \"/tmp/o\"\n", Path::new("c.toml")).unwrap();
        assert!(plain.cluster.is_none());
    }

    #[test]
    fn ledger_times_read_as_unix_milliseconds() {
        assert_eq!(parse_time_ms("1970-01-01T00:00:00.000Z"), Some(0));
        assert_eq!(parse_time_ms("2026-12-16T14:11:22.135Z"), Some(1_797_430_282_135));
        assert_eq!(parse_time_ms("2026-12-16T14:11:22Z"), None);
    }
}
