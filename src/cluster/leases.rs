//! Stream cameras owned by one instance at a time: a key-value lease per camera in a bucket
//! whose entries expire after `lease_seconds` unless the owner renews them (compare-and-set on
//! the revision it holds). When the owner dies its lease expires and another instance creates
//! it (create-only): the camera moves within one lease time plus one renewal period.

use super::{token, unix_ms, Cluster};
use crate::error::Result;
use async_nats::jetstream::kv;

/// A lease this instance holds on a camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lease {
    /// The entry's revision.
    pub revision: u64,
}

fn value(instance: &str) -> bytes::Bytes {
    bytes::Bytes::from(serde_json::json!({ "instance": instance, "beat_ms": unix_ms() }).to_string())
}

impl Cluster {
    /// Takes the lease on `camera` if nobody holds it (or this instance held it before a
    /// restart): `None` when another instance owns it.
    pub fn acquire_lease(&self, camera: &str) -> Result<Option<Lease>> {
        let h = self.handles()?;
        let (kv, key, me) = (h.leases.clone(), token(camera), self.settings.instance.clone());
        self.call("take a lease", async move {
            match kv.create(&key, value(&me)).await {
                Ok(revision) => return Ok(Some(Lease { revision })),
                Err(e) if e.kind() == kv::CreateErrorKind::AlreadyExists => {}
                Err(e) => return Err(e.to_string()),
            }
            let Some(entry) = kv.entry(&key).await.map_err(|e| e.to_string())? else { return Ok(None) };
            if entry.operation == kv::Operation::Put && !owned_by(&entry, &me) {
                return Ok(None);
            }
            match kv.update(&key, value(&me), entry.revision).await {
                Ok(revision) => Ok(Some(Lease { revision })),
                Err(_) => Ok(None),
            }
        })
    }

    /// Renews a lease: `None` when it was lost (expired and taken by another instance).
    ///
    /// A lease that expired while this owner could not reach the server (an outage, a server
    /// restart longer than the lease) and that nobody else took meanwhile is made again: the
    /// owner kept streaming all along, so the camera stays where it is.
    pub fn renew_lease(&self, camera: &str, lease: Lease) -> Result<Option<Lease>> {
        let h = self.handles()?;
        let (kv, key, me) = (h.leases.clone(), token(camera), self.settings.instance.clone());
        self.call("renew a lease", async move {
            match kv.update(&key, value(&me), lease.revision).await {
                Ok(revision) => return Ok(Some(Lease { revision })),
                Err(e) if e.kind() == kv::UpdateErrorKind::WrongLastRevision => {}
                Err(e) => return Err(e.to_string()),
            }
            match kv.create(&key, value(&me)).await {
                Ok(revision) => return Ok(Some(Lease { revision })),
                Err(e) if e.kind() == kv::CreateErrorKind::AlreadyExists => {}
                Err(e) => return Err(e.to_string()),
            }
            // Still ours under another revision (a renewal whose answer was lost)?
            let Some(entry) = kv.entry(&key).await.map_err(|e| e.to_string())? else { return Ok(None) };
            if entry.operation != kv::Operation::Put || !owned_by(&entry, &me) {
                return Ok(None);
            }
            Ok(kv.update(&key, value(&me), entry.revision).await.ok().map(|revision| Lease { revision }))
        })
    }

    /// Gives a lease up (a clean stop), so another instance takes the camera at once.
    pub fn release_lease(&self, camera: &str, lease: Lease) {
        if let Ok(h) = self.handles() {
            let (kv, key) = (h.leases.clone(), token(camera));
            let _ = self
                .call("release a lease", async move { kv.delete_expect_revision(&key, Some(lease.revision)).await });
        }
    }

    /// Every lease held now: camera → instance.
    pub fn leases(&self) -> Result<Vec<(String, String)>> {
        use futures_util::StreamExt;
        let h = self.handles()?;
        let kv = h.leases.clone();
        self.call("list leases", async move {
            let mut keys = kv.keys().await.map_err(|e| e.to_string())?;
            let mut out = Vec::new();
            while let Some(k) = keys.next().await {
                let k = k.map_err(|e| e.to_string())?;
                if let Some(v) = kv.get(&k).await.map_err(|e| e.to_string())? {
                    let owner = serde_json::from_slice::<serde_json::Value>(&v)
                        .ok()
                        .and_then(|v| v["instance"].as_str().map(str::to_string))
                        .unwrap_or_default();
                    out.push((k, owner));
                }
            }
            Ok::<_, String>(out)
        })
    }

    /// The instances that announced themselves in the last minute, with what they said.
    pub fn instances(&self) -> Result<Vec<(String, serde_json::Value)>> {
        use futures_util::StreamExt;
        let h = self.handles()?;
        let kv = h.instances.clone();
        self.call("list instances", async move {
            let mut keys = kv.keys().await.map_err(|e| e.to_string())?;
            let mut out = Vec::new();
            while let Some(k) = keys.next().await {
                let k = k.map_err(|e| e.to_string())?;
                if let Some(v) = kv.get(&k).await.map_err(|e| e.to_string())? {
                    out.push((k, serde_json::from_slice(&v).unwrap_or_default()));
                }
            }
            Ok::<_, String>(out)
        })
    }
}

/// True when the lease `entry` names instance `me` as its owner.
fn owned_by(entry: &kv::Entry, me: &str) -> bool {
    serde_json::from_slice::<serde_json::Value>(&entry.value).ok().is_some_and(|v| v["instance"].as_str() == Some(me))
}
