//! Every instance's checkpoints witnessed outside it: each checkpoint line its ledger gains is
//! published, as written, to the cluster's checkpoint stream (subject per instance,
//! `Nats-Msg-Id` = instance and record number, so a republished one is collapsed).
//! `verify --cluster` reads them back and requires each to be, byte for byte, the record of that
//! number in the instance's ledger: a ledger cut back or rewritten after a checkpoint was
//! witnessed no longer matches.

use super::Cluster;
use crate::error::{Error, Result};
use crate::pipeline::Stop;
use serde::{Deserialize, Serialize};
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// A checkpoint as the stream witnessed it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Witnessed {
    /// The instance whose ledger it is from.
    pub instance: String,
    /// Its record number.
    pub seq: u64,
    /// The ledger line, without its newline.
    pub line: String,
}

/// Tails one instance's ledger and publishes its new checkpoints.
pub struct Publisher {
    ledger: PathBuf,
    offset: u64,
    /// The last record number witnessed.
    last: Option<u64>,
}

fn seq_of(line: &str) -> Option<u64> {
    let rest = line.strip_prefix("{\"seq\":")?;
    rest[..rest.find(',')?].parse().ok()
}

impl Publisher {
    /// Starts after the last checkpoint the stream already holds for this instance.
    pub fn new(cluster: &Cluster, ledger: &Path) -> Publisher {
        let last = cluster.last_witnessed().ok().flatten();
        Publisher { ledger: ledger.to_path_buf(), offset: 0, last }
    }

    /// Publishes the checkpoints written since the last call; what could not be published
    /// (NATS unreachable) is tried again next time.
    pub fn publish_new(&mut self, cluster: &Cluster) -> Result<usize> {
        let mut f = std::fs::File::open(&self.ledger).map_err(|e| Error::io(&self.ledger, e))?;
        f.seek(SeekFrom::Start(self.offset)).map_err(|e| Error::io(&self.ledger, e))?;
        let mut text = Vec::new();
        f.read_to_end(&mut text).map_err(|e| Error::io(&self.ledger, e))?;
        // Only whole lines: the writer may be in the middle of one.
        let Some(end) = text.iter().rposition(|b| *b == b'\n') else { return Ok(0) };
        let mut published = 0;
        let mut consumed = 0usize;
        let lines: Vec<&[u8]> = text[..=end].split_inclusive(|b| *b == b'\n').collect();
        for (k, raw) in lines.iter().enumerate() {
            let line = String::from_utf8_lossy(raw).trim_end_matches('\n').to_string();
            if line.contains("\"kind\":\"checkpoint\"") {
                if let Some(seq) = seq_of(&line) {
                    if self.last.is_none_or(|l| seq > l) {
                        if let Err(e) = cluster.witness(seq, &line) {
                            // This one and the checkpoints after it wait for the next call.
                            let waiting = lines[k..]
                                .iter()
                                .filter(|l| String::from_utf8_lossy(l).contains("\"kind\":\"checkpoint\""))
                                .count();
                            cluster.counters.witness_pending.store(waiting as u64, Ordering::Relaxed);
                            return Err(e);
                        }
                        self.last = Some(seq);
                        published += 1;
                    }
                }
            }
            consumed += raw.len();
            self.offset += raw.len() as u64;
        }
        debug_assert!(consumed <= end + 1);
        cluster.counters.witness_pending.store(0, Ordering::Relaxed);
        Ok(published)
    }

    /// Publishes every second until `stop`, then once more (the final checkpoint).
    pub fn run(&mut self, cluster: &Cluster, stop: &Stop) {
        let (tx, rx) = crossbeam_channel::bounded::<()>(1);
        stop.wake_on_stop(tx);
        loop {
            if let Err(e) = self.publish_new(cluster) {
                tracing::debug!(error = %e, "checkpoints not witnessed yet; trying again");
            }
            if stop.is_stopped() {
                return;
            }
            let _ = rx.recv_timeout(Duration::from_secs(1));
        }
    }
}

impl Cluster {
    /// Publishes one checkpoint line of this instance's ledger.
    pub fn witness(&self, seq: u64, line: &str) -> Result<()> {
        self.handles()?;
        let id = format!("{}:{seq}", self.settings.instance);
        let subject = self.settings.checkpoint_subject(&self.settings.instance);
        self.publish_once("witness a checkpoint", subject, &id, bytes::Bytes::from(line.to_string()))
    }

    /// The record number of this instance's last witnessed checkpoint.
    fn last_witnessed(&self) -> Result<Option<u64>> {
        let h = self.handles()?;
        let (s, subject) = (h.checkpoints.clone(), self.settings.checkpoint_subject(&self.settings.instance));
        let found = self.call("read the last witnessed checkpoint", async move {
            match s.get_last_raw_message_by_subject(&subject).await {
                Ok(m) => Ok(Some(m.payload)),
                Err(e) if e.kind() == async_nats::jetstream::stream::LastRawMessageErrorKind::NoMessageFound => {
                    Ok(None)
                }
                Err(e) => Err(e.to_string()),
            }
        })?;
        Ok(found.and_then(|p| seq_of(&String::from_utf8_lossy(&p))))
    }

    /// Every checkpoint the stream witnessed, of every instance.
    pub fn witnessed(&self) -> Result<Vec<Witnessed>> {
        let h = self.handles()?;
        let mut s = h.checkpoints.clone();
        let prefix = format!("{}.checkpoints.", self.settings.name);
        let (first, last) = self.call("read the checkpoint stream", async move {
            s.info().await.map(|i| (i.state.first_sequence, i.state.last_sequence))
        })?;
        let mut out = Vec::new();
        if last == 0 {
            return Ok(out);
        }
        for n in first..=last {
            let s = h.checkpoints.clone();
            let m = self.call("read a witnessed checkpoint", async move { s.get_raw_message(n).await });
            let Ok(m) = m else { continue };
            let line = String::from_utf8_lossy(&m.payload).to_string();
            let (Some(instance), Some(seq)) = (m.subject.as_str().strip_prefix(&prefix), seq_of(&line)) else {
                continue;
            };
            out.push(Witnessed { instance: instance.to_string(), seq, line });
        }
        Ok(out)
    }
}

/// Writes witnessed checkpoints to a file (JSON Lines), for a verification away from NATS.
pub fn export(path: &Path, list: &[Witnessed]) -> Result<()> {
    let mut text = String::new();
    for w in list {
        text.push_str(&serde_json::to_string(w).unwrap_or_default());
        text.push('\n');
    }
    crate::media::still::write_atomic(path, text.as_bytes())
}

/// Reads a file written by [`export`].
pub fn import(path: &Path) -> Result<Vec<Witnessed>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| Error::decode(path.to_path_buf(), format!("line {}: {e}", i + 1)))
        })
        .collect()
}
