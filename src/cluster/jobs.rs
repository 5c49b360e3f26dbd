//! Recordings as jobs: published by whichever instance sees a file settle (the same file seen
//! by several instances is one message: `Nats-Msg-Id` is the file's identity), taken by one
//! instance through the camera's durable pull consumer, acknowledged explicitly when done,
//! its progress acknowledged during a long file, delivered again after a crash (`ack_wait`).

use super::{token, Cluster, Handles};
use crate::error::{Error, Result};
use async_nats::jetstream::{self, consumer, AckKind};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, SystemTime};

/// A recording to flatten.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Job {
    /// The camera whose watched folder holds it.
    pub camera: String,
    /// Its absolute path (on the storage every instance sees).
    pub path: PathBuf,
    /// Its size when it settled.
    pub size: u64,
    /// Its modification time when it settled (ns since the epoch).
    pub modified_ns: u128,
    /// The instance that saw it settle.
    pub found_by: String,
}

impl Job {
    /// The job's identity: the same file in the same version, whoever saw it.
    pub fn identity(&self) -> String {
        let text = format!("{}\0{}\0{}\0{}", self.camera, self.path.to_string_lossy(), self.size, self.modified_ns);
        crate::provenance::record::sha256_hex(text.as_bytes())
    }
}

/// A job delivered to this instance, to be acknowledged.
pub struct Delivery {
    /// The job.
    pub job: Job,
    /// How many times it was delivered (1 the first time).
    pub delivered: i64,
    msg: Arc<jetstream::Message>,
}

impl Cluster {
    /// Publishes a settled file as a job; waits for the server's acknowledgement.
    pub fn publish_job(&self, camera: &str, path: &Path, size: u64, modified: Option<SystemTime>) -> Result<()> {
        // The job stream must exist before a publication can land in it.
        self.handles()?;
        let job = Job {
            camera: camera.to_string(),
            path: path.to_path_buf(),
            size,
            modified_ns: modified
                .and_then(|m| m.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos()),
            found_by: self.settings.instance.clone(),
        };
        let payload = bytes::Bytes::from(serde_json::to_vec(&job).unwrap_or_default());
        self.publish_once("publish a job", self.settings.job_subject(camera), &job.identity(), payload)
    }

    fn consumer(&self, h: &Handles, camera: &str) -> Result<consumer::PullConsumer> {
        if let Some(c) = self.consumers.lock().ok().and_then(|c| c.get(camera).cloned()) {
            return Ok(c);
        }
        let durable = format!("jobs-{}", token(camera));
        let cfg = consumer::pull::Config {
            durable_name: Some(durable.clone()),
            filter_subject: self.settings.job_subject(camera),
            ack_policy: consumer::AckPolicy::Explicit,
            ack_wait: self.settings.ack_wait,
            // The delivery limit is kept by the claim (attempts that started work), so that a
            // job put back while another instance holds its content is not counted.
            max_deliver: -1,
            ..Default::default()
        };
        let stream = h.jobs.clone();
        let c =
            self.call("make the job consumer", async move { stream.get_or_create_consumer(&durable, cfg).await })?;
        if let Ok(mut m) = self.consumers.lock() {
            m.insert(camera.to_string(), c.clone());
        }
        Ok(c)
    }

    /// The next job of `camera`, waiting up to `wait` for one.
    pub fn next_job(&self, camera: &str, wait: Duration) -> Result<Option<Delivery>> {
        use futures_util::StreamExt;
        let h = self.handles()?;
        let c = self.consumer(&h, camera)?;
        let wait = wait.clamp(Duration::from_millis(100), Duration::from_secs(4));
        let msg = self.call("fetch a job", async move {
            let mut batch = c.fetch().max_messages(1).expires(wait).messages().await.map_err(|e| e.to_string())?;
            match batch.next().await {
                Some(Ok(m)) => Ok(Some(m)),
                Some(Err(e)) => Err(e.to_string()),
                None => Ok(None),
            }
        })?;
        let Some(msg) = msg else { return Ok(None) };
        let delivered = msg.info().map(|i| i.delivered).unwrap_or(1);
        let job: Job = match serde_json::from_slice(&msg.payload) {
            Ok(j) => j,
            Err(e) => {
                // Not ours to read: ended, so it does not come back forever.
                let _ = self.call("end a bad job", msg.ack_with(AckKind::Term));
                return Err(Error::decode(PathBuf::from(msg.subject.as_str()), format!("a job that is not JSON: {e}")));
            }
        };
        self.counters.jobs_taken.fetch_add(1, Ordering::Relaxed);
        if delivered > 1 {
            self.counters.jobs_redelivered.fetch_add(1, Ordering::Relaxed);
        }
        Ok(Some(Delivery { job, delivered, msg: Arc::new(msg) }))
    }

    /// Tells the server this job is still being worked on (resets its `ack_wait`).
    pub fn progress(&self, d: &Delivery) -> Result<()> {
        let m = d.msg.clone();
        self.call("acknowledge progress", async move { m.ack_with(AckKind::Progress).await })
    }

    /// The job is finished (flattened, failed or a duplicate, as recorded): acknowledged and
    /// confirmed by the server, so it is never delivered again.
    pub fn finished(&self, d: &Delivery) -> Result<()> {
        let m = d.msg.clone();
        self.call("acknowledge a job", async move { m.double_ack().await })
    }

    /// The job goes back to the queue, delivered again after `delay`.
    pub fn put_back(&self, d: &Delivery, delay: Duration) -> Result<()> {
        self.counters.put_back.fetch_add(1, Ordering::Relaxed);
        let m = d.msg.clone();
        self.call("put a job back", async move { m.ack_with(AckKind::Nak(Some(delay))).await })
    }

    /// Keeps a job and its claim alive while `work` runs: every third of `ack_wait`, a
    /// progress acknowledgement and a renewed claim. Returns what `work` returned.
    pub fn while_working<T>(&self, d: &Delivery, held: &super::Held, work: impl FnOnce() -> T) -> T {
        let every = self.settings.ack_wait / 3;
        let m = d.msg.clone();
        let claims = self.handles().ok().map(|h| h.claims.clone());
        let held = held.clone();
        let instance = self.settings.instance.clone();
        let beat = self.rt.spawn(async move {
            loop {
                tokio::time::sleep(every).await;
                let _ = tokio::time::timeout(super::DEADLINE, m.ack_with(AckKind::Progress)).await;
                if let Some(kv) = &claims {
                    let _ = tokio::time::timeout(super::DEADLINE, held.renew(kv, &instance)).await;
                }
            }
        });
        let out = work();
        beat.abort();
        out
    }

    /// Jobs waiting and jobs being worked on, over all cameras.
    pub fn queue_depth(&self) -> Result<(u64, u64)> {
        let h = self.handles()?;
        let mut s = h.jobs.clone();
        let msgs = self.call("read the job stream", async move { s.info().await.map(|i| i.state.messages) })?;
        let mut ack_pending = 0u64;
        let names: Vec<consumer::PullConsumer> =
            self.consumers.lock().map(|c| c.values().cloned().collect()).unwrap_or_default();
        for mut c in names {
            let n = self.call("read a consumer", async move { c.info().await.map(|i| i.num_ack_pending as u64) })?;
            ack_pending += n;
        }
        Ok((msgs, ack_pending))
    }

    /// Every consumer of the job stream with its pending and unacknowledged counts.
    pub fn job_consumers(&self) -> Result<Vec<(String, u64, u64)>> {
        use futures_util::StreamExt;
        let h = self.handles()?;
        let s = h.jobs.clone();
        self.call("list job consumers", async move {
            let mut out = Vec::new();
            let mut list = s.consumers();
            while let Some(c) = list.next().await {
                let c = c.map_err(|e| e.to_string())?;
                out.push((c.name.clone(), c.num_pending, c.num_ack_pending as u64));
            }
            Ok::<_, String>(out)
        })
    }

    /// Jobs of `camera` waiting or being worked on.
    pub fn pending(&self, camera: &str) -> Result<u64> {
        let h = self.handles()?;
        let mut c = self.consumer(&h, camera)?;
        self.call("read a consumer", async move { c.info().await.map(|i| i.num_pending + i.num_ack_pending as u64) })
    }

    /// Messages in the job stream (jobs not yet finished).
    pub fn jobs_left(&self) -> Result<u64> {
        let h = self.handles()?;
        let mut s = h.jobs.clone();
        self.call("read the job stream", async move { s.info().await.map(|i| i.state.messages) })
    }
}
