//! The ledger's single writer as a thread fed by a bounded channel: producers (decode, remap,
//! encode stages) send records and wait for the acknowledgement; the writer takes every record
//! waiting, writes them, makes them durable with one `fsync` (group commit) and only then
//! acknowledges each one. An acknowledged record survives a crash.

use super::record::Kind;
use super::Ledger;
use crate::error::{Error, Result};
use crossbeam_channel::{bounded, Receiver, Sender};
use serde_json::Value;
use std::path::Path;
use std::thread::JoinHandle;

/// Most records one group commit takes.
const MAX_GROUP: usize = 4096;

enum Msg {
    Record { kind: Kind, body: Value, ack: Sender<Result<u64>> },
    Close { ack: Sender<Result<()>> },
}

/// A handle to the writer thread; cheap to clone, one per producer.
#[derive(Clone)]
pub struct LedgerClient {
    tx: Sender<Msg>,
}

/// The writer thread itself; closing it writes the stop record and a final checkpoint.
pub struct LedgerWriter {
    client: LedgerClient,
    thread: Option<JoinHandle<()>>,
}

fn gone() -> Error {
    Error::Internal("the ledger writer has stopped".into())
}

impl LedgerWriter {
    /// Starts the writer thread for an open ledger.
    pub fn spawn(mut ledger: Ledger) -> LedgerWriter {
        let (tx, rx): (Sender<Msg>, Receiver<Msg>) = bounded(MAX_GROUP);
        let thread = std::thread::Builder::new()
            .name("ledger-writer".into())
            .spawn(move || {
                let mut acks: Vec<(Sender<Result<u64>>, Result<u64>)> = Vec::new();
                while let Ok(first) = rx.recv() {
                    let mut next = Some(first);
                    let mut close = None;
                    while let Some(msg) = next.take() {
                        match msg {
                            Msg::Record { kind, body, ack } => {
                                let r = ledger.append(kind, body);
                                acks.push((ack, r));
                            }
                            Msg::Close { ack } => {
                                close = Some(ack);
                                break;
                            }
                        }
                        if acks.len() < MAX_GROUP {
                            next = rx.try_recv().ok();
                        }
                    }
                    let committed = ledger.commit();
                    for (ack, r) in acks.drain(..) {
                        let r = match (&committed, r) {
                            (Ok(()), r) => r,
                            (Err(e), _) => Err(Error::Internal(format!("ledger commit failed: {e}"))),
                        };
                        let _ = ack.send(r);
                    }
                    if let Some(ack) = close {
                        let _ = ack.send(ledger.close());
                        return;
                    }
                }
            })
            .ok();
        LedgerWriter { client: LedgerClient { tx }, thread }
    }

    /// A producer handle.
    pub fn client(&self) -> LedgerClient {
        self.client.clone()
    }

    /// Writes the stop record and final checkpoint, and waits for the thread.
    pub fn close(mut self) -> Result<()> {
        let (ack, rx) = bounded(1);
        self.client.tx.send(Msg::Close { ack }).map_err(|_| gone())?;
        let r = rx.recv().map_err(|_| gone())?;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        r
    }
}

impl LedgerClient {
    /// Records the finished file `tmp` as the output `path` and renames it into place once its
    /// record is durable (see [`Ledger::publish`]).
    pub fn publish_file(&self, path: &Path, tmp: &Path, mut body: Value) -> Result<u64> {
        let bytes = std::fs::read(tmp).map_err(|e| Error::io(tmp, e))?;
        if let Ok(f) = std::fs::File::open(tmp) {
            let _ = f.sync_all();
        }
        let abs = super::absolute(path);
        super::ledger::describe_output(&mut body, &abs, tmp, &bytes);
        let seq = self.append(Kind::Output, body)?;
        super::ledger::rename_into_place(tmp, &abs)?;
        Ok(seq)
    }

    /// Writes `bytes` under a temporary name beside `path`, records it and renames it.
    pub fn publish(&self, path: &Path, bytes: &[u8], body: Value) -> Result<u64> {
        let abs = super::absolute(path);
        let tmp = super::ledger::write_temp(&abs, bytes)?;
        self.publish_file(&abs, &tmp, body)
    }

    /// Appends a record (`kind` a [`Kind`] or its name) and returns its sequence number once
    /// it is durable.
    pub fn append<K>(&self, kind: K, body: Value) -> Result<u64>
    where
        K: TryInto<Kind>,
        K::Error: std::fmt::Display,
    {
        let kind = kind.try_into().map_err(|e| Error::param("record kind", "?", e.to_string()))?;
        let (ack, rx) = bounded(1);
        self.tx.send(Msg::Record { kind, body, ack }).map_err(|_| gone())?;
        rx.recv().map_err(|_| gone())?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn many_producers_get_durable_consecutive_records() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("l.jsonl");
        let (l, _) = Ledger::open(&path, None).unwrap();
        let w = LedgerWriter::spawn(l);
        let mut seqs: Vec<u64> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..4)
                .map(|p| {
                    let c = w.client();
                    s.spawn(move || {
                        (0..250)
                            .map(|i| c.append("frame", serde_json::json!({"p": p, "i": i})).unwrap())
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
        });
        w.close().unwrap();
        seqs.sort();
        seqs.dedup();
        assert_eq!(seqs.len(), 1000);
        let report = crate::provenance::verify(&path, &Default::default(), None).unwrap();
        assert!(report.clean_end);
        assert!(report.records >= 1003);
    }
}
