//! Once by content across the cluster: a key-value claim per content SHA-256, made with
//! create-only semantics (the server refuses a second `create`), renewed while the work goes
//! on, finished as `processed` or `failed`. A claim not renewed for `ack_wait` (its holder
//! died) is taken over by compare-and-set on its revision, counting attempts: past
//! `max_deliver` attempts the recording is recorded as failed.

use super::{unix_ms, Cluster};
use crate::error::Result;
use async_nats::jetstream::kv;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The value of a claim.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ClaimValue {
    /// The path the content was taken under.
    pub path: String,
    /// The instance that holds (or finished) it.
    pub instance: String,
    /// `working`, `released` (put down, free to take), `processed` or `failed`.
    pub state: String,
    /// Attempts that started work.
    pub attempts: u32,
    /// When the holder last renewed it (ms since the epoch, the holder's clock).
    pub beat_ms: u64,
}

/// A claim this instance holds.
#[derive(Debug, Clone)]
pub struct Held {
    /// The content's SHA-256 (the key).
    pub sha: String,
    /// The path it was taken under.
    pub path: String,
    /// Which attempt this is.
    pub attempts: u32,
    revision: Arc<AtomicU64>,
}

/// What a claim on content found.
#[derive(Debug)]
pub enum Claim {
    /// This instance holds it now: do the work.
    Ours(Held),
    /// It was finished: `state` is `processed` or `failed`, under `path`, by `instance`.
    Done {
        /// The path it was finished under.
        path: String,
        /// `processed` or `failed`.
        state: String,
        /// Who finished it.
        instance: String,
    },
    /// Another instance is working on it and renewing its claim.
    Busy {
        /// The holder.
        instance: String,
    },
    /// Its holder stopped renewing it (died): it may be taken over after checking that the
    /// holder did not in fact finish it (`take_over`).
    Stale {
        /// The claim as it was left.
        left: ClaimValue,
        /// Its revision (for the compare-and-set).
        revision: u64,
    },
}

fn encode(v: &ClaimValue) -> bytes::Bytes {
    bytes::Bytes::from(serde_json::to_vec(v).unwrap_or_default())
}

impl Held {
    /// Renews the claim (compare-and-set on the revision it holds): false when it was lost,
    /// an error when the server did not answer.
    pub(super) async fn renew(&self, kv: &kv::Store, instance: &str) -> std::result::Result<bool, String> {
        let v = ClaimValue {
            path: self.path.clone(),
            instance: instance.to_string(),
            state: "working".into(),
            attempts: self.attempts,
            beat_ms: unix_ms(),
        };
        match kv.update(&self.sha, encode(&v), self.revision.load(Ordering::SeqCst)).await {
            Ok(rev) => {
                self.revision.store(rev, Ordering::SeqCst);
                Ok(true)
            }
            Err(e) if e.kind() == kv::UpdateErrorKind::WrongLastRevision => Ok(false),
            Err(e) => Err(e.to_string()),
        }
    }
}

impl Cluster {
    /// Claims content `sha` for the file at `path`.
    pub fn claim(&self, sha: &str, path: &str) -> Result<Claim> {
        let h = self.handles()?;
        let me = self.settings.instance.clone();
        let stale_after = self.settings.ack_wait.as_millis() as u64;
        let v = ClaimValue {
            path: path.into(),
            instance: me.clone(),
            state: "working".into(),
            attempts: 1,
            beat_ms: unix_ms(),
        };
        let (kv, key) = (h.claims.clone(), sha.to_string());
        self.call("claim content", async move {
            for _ in 0..3 {
                match kv.create(&key, encode(&v)).await {
                    Ok(rev) => {
                        return Ok(Claim::Ours(Held {
                            sha: key.clone(),
                            path: v.path.clone(),
                            attempts: 1,
                            revision: Arc::new(AtomicU64::new(rev)),
                        }))
                    }
                    Err(e) if e.kind() == kv::CreateErrorKind::AlreadyExists => {}
                    Err(e) => return Err(e.to_string()),
                }
                let Some(entry) = kv.entry(&key).await.map_err(|e| e.to_string())? else { continue };
                if entry.operation != kv::Operation::Put {
                    continue;
                }
                let left: ClaimValue = match serde_json::from_slice(&entry.value) {
                    Ok(l) => l,
                    // A value this program did not write: start the claim again.
                    Err(_) => {
                        return Ok(Claim::Stale {
                            left: ClaimValue { attempts: 0, ..v.clone() },
                            revision: entry.revision,
                        })
                    }
                };
                return Ok(match left.state.as_str() {
                    "processed" | "failed" => {
                        Claim::Done { path: left.path, state: left.state, instance: left.instance }
                    }
                    "working" if left.instance != me && unix_ms().saturating_sub(left.beat_ms) < stale_after => {
                        Claim::Busy { instance: left.instance }
                    }
                    _ => Claim::Stale { left, revision: entry.revision },
                });
            }
            Err("the claim changed three times while being read".into())
        })
    }

    /// Takes over a stale claim as attempt `left.attempts + 1` (compare-and-set): `None` when
    /// another instance was faster.
    pub fn take_over(&self, sha: &str, path: &str, left: &ClaimValue, revision: u64) -> Result<Option<Held>> {
        let h = self.handles()?;
        let attempts = left.attempts + 1;
        let v = ClaimValue {
            path: path.into(),
            instance: self.settings.instance.clone(),
            state: "working".into(),
            attempts,
            beat_ms: unix_ms(),
        };
        let (kv, key) = (h.claims.clone(), sha.to_string());
        let path = path.to_string();
        self.call("take over a claim", async move {
            match kv.update(&key, encode(&v), revision).await {
                Ok(rev) => Ok(Some(Held { sha: key, path, attempts, revision: Arc::new(AtomicU64::new(rev)) })),
                Err(e) if e.kind() == kv::UpdateErrorKind::WrongLastRevision => Ok(None),
                Err(e) => Err(e.to_string()),
            }
        })
    }

    /// Ends a claim as `processed`, `failed` or `released` (put down for another to take):
    /// false when it was no longer held (taken over).
    pub fn settle_claim(&self, held: &Held, state: &str) -> Result<bool> {
        let h = self.handles()?;
        let v = ClaimValue {
            path: held.path.clone(),
            instance: self.settings.instance.clone(),
            state: state.into(),
            attempts: held.attempts,
            beat_ms: unix_ms(),
        };
        let (kv, key, rev) = (h.claims.clone(), held.sha.clone(), held.revision.clone());
        self.call("settle a claim", async move {
            match kv.update(&key, encode(&v), rev.load(Ordering::SeqCst)).await {
                Ok(r) => {
                    rev.store(r, Ordering::SeqCst);
                    Ok(true)
                }
                Err(e) if e.kind() == kv::UpdateErrorKind::WrongLastRevision => Ok(false),
                Err(e) => Err(e.to_string()),
            }
        })
    }

    /// Whether this instance still holds the claim (nobody took it over), renewing it when it
    /// does (compare-and-set): from then on another instance that reads it finds it busy, and
    /// one that read it stale just before fails its own compare-and-set. An error when the
    /// server does not answer.
    pub fn renew_claim(&self, held: &Held) -> Result<bool> {
        let h = self.handles()?;
        let (kv, held, me) = (h.claims.clone(), held.clone(), self.settings.instance.clone());
        self.call("renew a claim", async move { held.renew(&kv, &me).await })
    }

    /// Every claim, by content.
    pub fn claims(&self) -> Result<Vec<(String, ClaimValue)>> {
        use futures_util::StreamExt;
        let h = self.handles()?;
        let kv = h.claims.clone();
        self.call("list claims", async move {
            let mut keys = kv.keys().await.map_err(|e| e.to_string())?;
            let mut out = Vec::new();
            while let Some(k) = keys.next().await {
                let k = k.map_err(|e| e.to_string())?;
                if let Some(v) = kv.get(&k).await.map_err(|e| e.to_string())? {
                    if let Ok(c) = serde_json::from_slice::<ClaimValue>(&v) {
                        out.push((k, c));
                    }
                }
            }
            Ok::<_, String>(out)
        })
    }
}
