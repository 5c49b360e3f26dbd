//! Provenance: the tamper-evident ledger of every input, frame and output (SPEC §5).
//!
//! JSON Lines in one canonical form, hash-chained, with RFC 9162 Merkle checkpoints signed by
//! Ed25519 when a key is configured; key rotation; one writer per ledger with group commit;
//! crash recovery; verification under the trust model of SPEC §5 and inclusion proofs. The
//! format is published in `docs/ledger.md` and checked by the independent verifier
//! `scripts/verify_ledger.py`.
//!
//! Paths inside the ledger's folder are recorded relative to it so that a case folder can be
//! moved ([`paths`]); a recorded output is never overwritten; the frames of a recording are
//! committed per recording by a sidecar of their hashes with a Merkle root ([`frames`]), and
//! any one frame's hash can be proven ([`proof`]).
//!
//! This module depends on nothing above it (only `crate::error`): re-creating outputs for
//! `verify --reproduce` is the pipeline's, handed in as a [`Reproducer`].
//!
//! It never rewrites an existing record: a ledger damaged anywhere but in a torn last line is
//! refused, not repaired.

pub mod body;
pub mod frames;
mod json;
pub mod keys;
mod ledger;
pub mod merkle;
pub mod paths;
pub mod proof;
pub mod record;
pub mod time;
mod verify;
mod writer;

pub use body::{Body, FileName, RecordedPath, Sha256};
pub use ledger::{merge, temp_name, Ledger, Recovery, DEFAULT_CHECKPOINT_EVERY};
pub use paths::absolute;
pub use record::Kind;
pub use verify::{read_records, verify, Options, Report, Reproducer, Trust};
pub use writer::{LedgerClient, LedgerWriter};
