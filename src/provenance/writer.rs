//! The ledger's single writer as a thread fed by a bounded channel: producers (decode, remap,
//! encode stages) send records and wait for the acknowledgement; the writer takes every record
//! waiting, writes them, makes them durable with one `fsync` (group commit) and only then
//! acknowledges each one. An acknowledged record survives a crash.

use super::body::{self, Body};
use super::paths::Base;
use super::record::{sha256_hex, Kind};
use super::Ledger;
use crate::error::{Error, Result};
use crossbeam_channel::{bounded, Receiver, Sender};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

/// Most records one group commit takes.
const MAX_GROUP: usize = 4096;

/// What the writer answers for an output: recorded (with the earlier record of the same path
/// and content, if any), refused before anything was recorded, or not made durable.
enum Reply {
    Recorded(u64, Option<u64>),
    Refused(Error),
    Failed(Error),
}

enum Msg {
    Record { kind: Kind, body: Value, ack: Sender<Result<u64>> },
    Output { abs: PathBuf, tmp: PathBuf, sha256: String, size: u64, body: Box<body::Output>, ack: Sender<Reply> },
    Close { ack: Sender<Result<()>> },
    Recorded { paths: Vec<PathBuf>, ack: Sender<Vec<bool>> },
}

enum Ack {
    Record(Sender<Result<u64>>, Result<u64>),
    Output(Sender<Reply>, Result<(u64, Option<u64>)>),
}

/// A handle to the writer thread; cheap to clone, one per producer.
#[derive(Clone)]
pub struct LedgerClient {
    tx: Sender<Msg>,
    /// The ledger's folder: bodies are put into recorded form before they are sent.
    base: Base,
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
        let base = ledger.base().clone();
        let thread = std::thread::Builder::new()
            .name("ledger-writer".into())
            .spawn(move || {
                let mut acks: Vec<Ack> = Vec::new();
                while let Ok(first) = rx.recv() {
                    let mut next = Some(first);
                    let mut close = None;
                    while let Some(msg) = next.take() {
                        match msg {
                            Msg::Record { kind, body, ack } => {
                                let r = ledger.append_encoded(kind, body);
                                acks.push(Ack::Record(ack, r));
                            }
                            Msg::Output { abs, tmp, sha256, size, body, ack } => {
                                let r = ledger.record_output(&abs, Some(&tmp), &sha256, size, *body);
                                acks.push(Ack::Output(ack, r));
                            }
                            Msg::Close { ack } => {
                                close = Some(ack);
                                break;
                            }
                            Msg::Recorded { paths, ack } => {
                                let _ = ack.send(paths.iter().map(|p| ledger.records_output(p)).collect());
                            }
                        }
                        if acks.len() < MAX_GROUP {
                            next = rx.try_recv().ok();
                        }
                    }
                    let committed = ledger.commit();
                    let failed = |e: &Error| e.again("ledger commit failed");
                    for a in acks.drain(..) {
                        match (a, &committed) {
                            (Ack::Record(ack, r), Ok(())) => {
                                let _ = ack.send(r);
                            }
                            (Ack::Record(ack, _), Err(e)) => {
                                let _ = ack.send(Err(failed(e)));
                            }
                            (Ack::Output(ack, Err(e)), _) => {
                                let _ = ack.send(Reply::Refused(e));
                            }
                            (Ack::Output(ack, Ok((seq, same_as))), Ok(())) => {
                                let _ = ack.send(Reply::Recorded(seq, same_as));
                            }
                            (Ack::Output(ack, Ok(_)), Err(e)) => {
                                let _ = ack.send(Reply::Failed(failed(e)));
                            }
                        }
                    }
                    if let Some(ack) = close {
                        let _ = ack.send(ledger.close());
                        return;
                    }
                }
            })
            .ok();
        LedgerWriter { client: LedgerClient { tx, base }, thread }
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
    /// record is durable (see [`Ledger::publish`]). Refused, with `tmp` removed, when the
    /// ledger records `path` with other content; with the same content `tmp` is removed and
    /// the file left as it is.
    pub fn publish_file(&self, path: &Path, tmp: &Path, body: body::Output) -> Result<u64> {
        let bytes = std::fs::read(tmp).map_err(|e| Error::io(tmp, e))?;
        if let Ok(f) = std::fs::File::open(tmp) {
            let _ = f.sync_all();
        }
        let abs = super::absolute(path);
        let (ack, rx) = bounded(1);
        let msg = Msg::Output {
            abs: abs.clone(),
            tmp: tmp.to_path_buf(),
            sha256: sha256_hex(&bytes),
            size: bytes.len() as u64,
            body: Box::new(body),
            ack,
        };
        self.tx.send(msg).map_err(|_| gone())?;
        match rx.recv().map_err(|_| gone())? {
            Reply::Recorded(seq, None) => {
                super::ledger::rename_into_place(tmp, &abs)?;
                Ok(seq)
            }
            Reply::Recorded(seq, Some(_)) => {
                let _ = std::fs::remove_file(tmp);
                Ok(seq)
            }
            Reply::Refused(e) => {
                let _ = std::fs::remove_file(tmp);
                Err(e)
            }
            Reply::Failed(e) => {
                // The ledger forgot the record (cut back to its last good one): nothing names tmp.
                let _ = std::fs::remove_file(tmp);
                Err(e)
            }
        }
    }

    /// Writes `bytes` under a temporary name beside `path`, records it and renames it.
    pub fn publish(&self, path: &Path, bytes: &[u8], body: body::Output) -> Result<u64> {
        let abs = super::absolute(path);
        let tmp = super::ledger::write_temp(&abs, bytes)?;
        self.publish_file(&abs, &tmp, body)
    }

    /// Which of `paths` the ledger records as outputs (not retired or lost since), as
    /// [`Ledger::records_output`] says.
    pub fn recorded_outputs(&self, paths: Vec<PathBuf>) -> Result<Vec<bool>> {
        let (ack, rx) = bounded(1);
        self.tx.send(Msg::Recorded { paths, ack }).map_err(|_| gone())?;
        rx.recv().map_err(|_| gone())
    }

    /// Appends a record (its kind the body's, its paths in recorded form, as
    /// [`Ledger::append`]) and returns its sequence number once it is durable.
    pub fn append<B: Body>(&self, body: B) -> Result<u64> {
        let (kind, body) = body::encode(body, &self.base)?;
        self.send(kind, body)
    }

    /// Appends a body given as JSON, exactly as given ([`Ledger::append_json`]).
    pub fn append_json(&self, kind: Kind, body: Value) -> Result<u64> {
        self.send(kind, body)
    }

    fn send(&self, kind: Kind, body: Value) -> Result<u64> {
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
                            .map(|i| c.append_json(Kind::Frame, serde_json::json!({"p": p, "i": i})).unwrap())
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
