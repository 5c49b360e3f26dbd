//! `flat360 keygen`, `flat360 verify` and `flat360 ledger prove | check-proof | stress`: the
//! examiner's tools for the provenance ledger.

use crate::error::{Error, Result};
use crate::provenance::merkle::{inclusion_path, leaf_hash, verify_inclusion, Hash};
use crate::provenance::{keys, read_records, record, verify, Ledger, Options};
use clap::{Args, Subcommand};
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `keygen`.
#[derive(Debug, Args)]
pub struct KeygenArgs {
    /// Where to write the secret key (the public key goes to FILE.pub).
    pub file: PathBuf,
}

/// Runs `keygen`.
pub fn keygen(a: KeygenArgs) -> Result<()> {
    let public = keys::generate(&a.file)?;
    println!("secret key: {} (keep it private)", a.file.display());
    println!("public key: {} (fingerprint {})", keys::public_path(&a.file).display(), keys::fingerprint(&public));
    Ok(())
}

/// Arguments of `verify`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The ledger (JSON Lines).
    pub ledger: PathBuf,
    /// Re-create every output from its recorded input and parameters and compare bytes.
    #[arg(long)]
    pub reproduce: bool,
    /// The trusted public key (FILE.pub from `keygen`).
    #[arg(long, value_name = "FILE")]
    pub public_key: Option<PathBuf>,
    /// A checkpoint line kept apart from the ledger; detects a truncated tail.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Do not re-hash the input and output files.
    #[arg(long)]
    pub skip_files: bool,
}

/// Runs `verify`.
pub fn run_verify(a: VerifyArgs) -> Result<()> {
    let opts = Options {
        public_key: a.public_key.clone(),
        retained_checkpoint: a.checkpoint.clone(),
        skip_files: a.skip_files,
    };
    let reproduce = |recipe: &serde_json::Value| crate::pipeline::reproduce::output_bytes(recipe);
    let r = verify(&a.ledger, &opts, if a.reproduce { Some(&reproduce) } else { None })?;
    println!(
        "ok: {} — {} records, {} checkpoints, {} signatures, {} files re-hashed{}",
        a.ledger.display(),
        r.records,
        r.checkpoints,
        r.signatures,
        r.files,
        if a.reproduce { format!(", {} outputs re-created bit for bit", r.reproduced) } else { String::new() }
    );
    if let Some(fp) = &r.key_fingerprint {
        let whose = if r.key_from_ledger {
            " (the ledger's own key; pass --public-key to check against a trusted one)"
        } else {
            ""
        };
        println!("signed by key {fp}{whose}");
    }
    if !r.clean_end {
        println!("note: the ledger does not end with a stop record (a writer may still be running)");
    }
    Ok(())
}

/// Arguments of `ledger`.
#[derive(Debug, Args)]
pub struct LedgerArgs {
    /// The ledger operation.
    #[command(subcommand)]
    pub op: LedgerOp,
}

/// Ledger operations.
#[derive(Debug, Subcommand)]
pub enum LedgerOp {
    /// Print an inclusion proof of one record against the latest checkpoint that covers it.
    Prove {
        /// The ledger.
        ledger: PathBuf,
        /// The record's sequence number.
        #[arg(long)]
        record: u64,
    },
    /// Check an inclusion proof printed by `prove`.
    CheckProof {
        /// The proof (JSON).
        proof: PathBuf,
        /// The trusted public key, to check the checkpoint's signature.
        #[arg(long, value_name = "FILE")]
        public_key: Option<PathBuf>,
    },
    /// Write N outputs with their records as fast as possible (crash and load testing).
    #[command(hide = true)]
    Stress {
        /// The ledger.
        ledger: PathBuf,
        /// Where the outputs go.
        #[arg(long)]
        out: PathBuf,
        /// How many outputs.
        #[arg(long, default_value_t = 1000)]
        count: u64,
        /// Plain records per output (group-commit load).
        #[arg(long, default_value_t = 0)]
        records_per_output: u64,
        /// Sign checkpoints with this key.
        #[arg(long)]
        signing_key: Option<PathBuf>,
    },
}

fn hex32(s: &str) -> Option<Hash> {
    hex::decode(s).ok().and_then(|b| b.try_into().ok())
}

/// Runs `ledger …`.
pub fn run_ledger(a: LedgerArgs) -> Result<()> {
    match a.op {
        LedgerOp::Prove { ledger, record: n } => {
            let recs = read_records(&ledger)?;
            let target = recs
                .get(n as usize)
                .ok_or_else(|| Error::param("--record", n, format!("the ledger has {} records", recs.len())))?;
            let cp = recs
                .iter()
                .rev()
                .find(|r| r.kind == "checkpoint" && r.body["tree_size"].as_u64().is_some_and(|s| s > n))
                .ok_or_else(|| Error::param("--record", n, "no checkpoint covers it yet"))?;
            let size = cp.body["tree_size"].as_u64().unwrap_or(0) as usize;
            let leaves: Vec<Hash> = recs[..size].iter().map(|r| leaf_hash(&r.canonical)).collect();
            let path = inclusion_path(n as usize, &leaves);
            let line = |r: &record::Record| {
                let (l, _, _) = record::encode(r.seq, &r.time, &r.kind, &r.prev, &r.body, |_| r.sig.clone());
                l
            };
            let proof = json!({
                "format": "flat360-inclusion-proof-v1",
                "record": line(target),
                "leaf_index": n,
                "tree_size": size,
                "root": cp.body["root"],
                "audit_path": path.iter().map(hex::encode).collect::<Vec<_>>(),
                "checkpoint": line(cp),
            });
            println!("{}", serde_json::to_string_pretty(&proof).unwrap_or_default());
            Ok(())
        }
        LedgerOp::CheckProof { proof, public_key } => {
            let text = std::fs::read_to_string(&proof).map_err(|e| Error::io(&proof, e))?;
            let p: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| Error::Decode { path: proof.clone(), reason: e.to_string() })?;
            let fail = |why: &str| Error::Decode { path: proof.clone(), reason: why.to_string() };
            let rec = record::parse(p["record"].as_str().unwrap_or("")).map_err(|e| fail(&format!("record: {e}")))?;
            let cp =
                record::parse(p["checkpoint"].as_str().unwrap_or("")).map_err(|e| fail(&format!("checkpoint: {e}")))?;
            if record::sha256_hex(&rec.canonical) != rec.hash || record::sha256_hex(&cp.canonical) != cp.hash {
                return Err(fail("a record's hash does not match its content"));
            }
            let size = cp.body["tree_size"].as_u64().ok_or_else(|| fail("checkpoint without tree_size"))?;
            let root = cp.body["root"].as_str().and_then(hex32).ok_or_else(|| fail("checkpoint without root"))?;
            let path: Vec<Hash> =
                p["audit_path"].as_array().into_iter().flatten().filter_map(|h| h.as_str().and_then(hex32)).collect();
            if rec.seq != p["leaf_index"].as_u64().unwrap_or(u64::MAX) {
                return Err(fail("leaf_index does not match the record's sequence number"));
            }
            if !verify_inclusion(rec.seq, size, &leaf_hash(&rec.canonical), &path, &root) {
                return Err(fail("the record is not included in the checkpoint's tree"));
            }
            let signed = match (&public_key, &cp.sig) {
                (Some(k), Some(sig)) => {
                    let key = keys::read_verifying(k)?;
                    if !keys::verify(&key, &hex::decode(&cp.hash).unwrap_or_default(), sig) {
                        return Err(fail("the checkpoint's signature does not verify with that key"));
                    }
                    " and the checkpoint's signature verifies"
                }
                (Some(_), None) => return Err(fail("the checkpoint is not signed")),
                _ => "",
            };
            println!(
                "ok: record {} is included in the tree of {} records with head {}{}",
                rec.seq,
                size,
                hex::encode(root),
                signed
            );
            Ok(())
        }
        LedgerOp::Stress { ledger, out, count, records_per_output, signing_key } => {
            let key = signing_key.as_deref().map(keys::read_signing).transpose()?;
            std::fs::create_dir_all(&out).map_err(|e| Error::io(&out, e))?;
            let (mut l, _) = Ledger::open(&ledger, key)?;
            let start = l.len();
            for i in 0..count {
                for k in 0..records_per_output {
                    l.append("frame", json!({ "index": i, "part": k }))?;
                }
                let name = out.join(format!("out_{start:08}_{i:08}.bin"));
                l.publish(
                    &name,
                    format!("output {i} of session starting at {start}\n").as_bytes(),
                    json!({ "view": "stress" }),
                )?;
            }
            l.close()
        }
    }
}
