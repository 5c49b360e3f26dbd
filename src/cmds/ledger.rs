//! `flat360 keygen`, `flat360 verify` and `flat360 ledger prove | check-proof | stress`: the
//! examiner's tools for the provenance ledger.

use crate::error::{Error, Result};
use crate::provenance::body::Output;
use crate::provenance::{keys, proof, verify, Kind, Ledger, Options, Trust};
use clap::{Args, Subcommand};
use ed25519_dalek::VerifyingKey;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `keygen`.
#[derive(Debug, Args)]
pub struct KeygenArgs {
    /// Where to write the secret key (the public key goes to FILE.pub).
    pub file: PathBuf,
    /// Make FILE the successor of this secret key: OLDKEY signs a rotation certificate, kept
    /// in FILE.rotation, which the ledger writer records when it opens a ledger last signed
    /// with OLDKEY (or an older key of its chain).
    #[arg(long, value_name = "OLDKEY")]
    pub rotate: Option<PathBuf>,
}

/// Runs `keygen`.
pub fn keygen(a: KeygenArgs) -> Result<()> {
    let public = match &a.rotate {
        Some(old) => {
            let (public, cert) = keys::generate_rotated(old, &a.file)?;
            println!(
                "rotation: {} (key {} endorses key {})",
                keys::rotation_path(&a.file).display(),
                keys::fingerprint(&cert.old),
                keys::fingerprint(&cert.new)
            );
            public
        }
        None => keys::generate(&a.file)?,
    };
    println!("secret key: {} (keep it private)", a.file.display());
    println!("public key: {} (fingerprint {})", keys::public_path(&a.file).display(), keys::fingerprint(&public));
    Ok(())
}

/// The keys of `--public-key` files and `--trust` files.
pub(crate) fn trusted_keys(public_keys: &[PathBuf], trust: &[PathBuf]) -> Result<Vec<VerifyingKey>> {
    let mut out = Vec::new();
    for p in public_keys {
        out.push(keys::read_verifying(p)?);
    }
    for t in trust {
        let listed = keys::read_trust_file(t)?;
        if listed.is_empty() {
            return Err(Error::decode(t.clone(), "the trust file lists no key"));
        }
        out.extend(listed);
    }
    Ok(out)
}

/// Arguments of `verify`.
#[derive(Debug, Args)]
pub struct VerifyArgs {
    /// The ledger (JSON Lines).
    #[arg(required_unless_present = "cluster")]
    pub ledger: Option<PathBuf>,
    /// Verify every instance ledger (`*.jsonl`) of a cluster's shared ledger folder and
    /// cross-check them (see docs/cluster.md).
    #[arg(long, value_name = "DIR", conflicts_with = "ledger")]
    pub cluster: Option<PathBuf>,
    /// With --cluster: the cluster's configuration, for its watched folders, output folder and
    /// NATS server (the checkpoint witness stream and the job queue).
    #[arg(long, value_name = "FILE", requires = "cluster")]
    pub config: Option<PathBuf>,
    /// With --cluster: the witnessed checkpoints from a file (written by --export-witness)
    /// instead of NATS.
    #[arg(long, value_name = "FILE", requires = "cluster")]
    pub witness: Option<PathBuf>,
    /// With --cluster: write the checkpoints the stream witnessed to FILE.
    #[arg(long, value_name = "FILE", requires = "config")]
    pub export_witness: Option<PathBuf>,
    /// Re-create every output from its recorded input and parameters and compare bytes.
    #[arg(long)]
    pub reproduce: bool,
    /// A trusted public key (FILE.pub from `keygen`); repeatable. With one, verify proves
    /// authenticity: every record covered by a checkpoint signed by a trusted key.
    #[arg(long, value_name = "FILE")]
    pub public_key: Vec<PathBuf>,
    /// A file listing trusted public keys, one per line (64 hex digits, then an optional
    /// label; `#` comments); repeatable.
    #[arg(long, value_name = "FILE")]
    pub trust: Vec<PathBuf>,
    /// A checkpoint line kept apart from the ledger; detects a truncated tail.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Accept records after the last checkpoint signed by a trusted key (a ledger still being
    /// written); they are counted, not vouched for.
    #[arg(long)]
    pub allow_open_tail: bool,
    /// Do not re-hash the input and output files (nor check frames sidecars).
    #[arg(long)]
    pub skip_files: bool,
    /// Look up files recorded by an absolute path outside the ledger's folder under DIR: at
    /// the longest tail of the recorded path that names a file there (a case folder that was
    /// moved finds its own files without it).
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
}

/// Runs `verify`.
pub fn run_verify(a: VerifyArgs) -> Result<()> {
    let opts = Options {
        trusted: trusted_keys(&a.public_key, &a.trust)?,
        retained_checkpoint: a.checkpoint.clone(),
        allow_open_tail: a.allow_open_tail,
        skip_files: a.skip_files,
        root: a.root.clone(),
    };
    let reproduce = crate::pipeline::reproduce::output_bytes;
    if let Some(dir) = &a.cluster {
        let files = super::cluster::ClusterFiles {
            config: a.config.as_deref(),
            witness: a.witness.as_deref(),
            export: a.export_witness.as_deref(),
        };
        return super::cluster::verify_cluster(dir, &files, &opts);
    }
    let ledger = a.ledger.clone().unwrap_or_default();
    let r = verify(&ledger, &opts, if a.reproduce { Some(&reproduce) } else { None })?;
    println!(
        "ok: {} — {} records, {} checkpoints, {} signatures, {} key rotations, {} files re-hashed{}{}{}",
        ledger.display(),
        r.records,
        r.checkpoints,
        r.signatures,
        r.rotations,
        r.files,
        match r.superseded {
            0 => String::new(),
            n => format!(
                " ({n} earlier version{} of watched files superseded, as recorded)",
                if n == 1 { "" } else { "s" }
            ),
        },
        if r.frames_records > 0 {
            format!(", {} frames in {} frames records checked against their sidecars", r.frames, r.frames_records)
        } else {
            String::new()
        },
        match (a.reproduce, r.not_reproducible) {
            (false, _) => String::new(),
            (true, 0) => format!(", {} outputs re-created bit for bit", r.reproduced),
            (true, n) => format!(
                ", {} outputs re-created bit for bit ({n} of a live stream cannot be: their recipes say so)",
                r.reproduced
            ),
        }
    );
    if a.reproduce && r.input_superseded > 0 {
        println!(
            "note: {} outputs not re-created: the version of the file they were made from was superseded \
             (replaced by the recorder, as the ledger records)",
            r.input_superseded
        );
    }
    if let Some(n) = r.kept_checkpoint {
        println!(
            "the kept checkpoint {} is record {n} of the ledger",
            a.checkpoint.as_deref().unwrap_or(&ledger).display()
        );
    }
    if !r.clean_end {
        println!("note: the ledger does not end with a stop record (a writer may still be running)");
    }
    let keys = if r.signing_keys.is_empty() { "none".to_string() } else { r.signing_keys.join(", ") };
    match r.trust {
        Trust::IntegrityOnly => println!(
            "integrity only: no trusted key given; authenticity not checked (signatures were checked against keys \
             the ledger announces itself: {keys})"
        ),
        Trust::Authentic => {
            println!("authentic: all {} records are covered by checkpoints signed by trusted keys ({keys})", r.records)
        }
        Trust::OpenTail { covered, uncovered } => println!(
            "authentic up to record {}: open tail: {uncovered} record{} after the last signed checkpoint {} not \
             covered (--allow-open-tail) (keys {keys})",
            covered.saturating_sub(1),
            if uncovered == 1 { "" } else { "s" },
            if uncovered == 1 { "is" } else { "are" },
        ),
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
    /// Print an inclusion proof of one record against the latest checkpoint that covers it,
    /// or (with --input and --frame) a proof of one decoded frame's hash.
    Prove {
        /// The ledger.
        ledger: PathBuf,
        /// The record's sequence number.
        #[arg(long, required_unless_present = "input", conflicts_with_all = ["input", "frame"])]
        record: Option<u64>,
        /// The recording whose frame to prove: its path (as recorded, as it is now, or its
        /// file name) or its SHA-256.
        #[arg(long, value_name = "PATH|SHA256", requires = "frame")]
        input: Option<String>,
        /// The frame's index (from 0, in decoding order).
        #[arg(long, value_name = "N", requires = "input")]
        frame: Option<u64>,
        /// Write the proof to FILE instead of standard output.
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
        /// Look up files recorded outside the ledger's folder under DIR (as for `verify`).
        #[arg(long, value_name = "DIR")]
        root: Option<PathBuf>,
    },
    /// Check a proof printed by `prove` (of a record or of a frame).
    CheckProof {
        /// The proof (JSON).
        proof: PathBuf,
        /// A trusted public key, to check the checkpoint's signature; repeatable.
        #[arg(long, value_name = "FILE")]
        public_key: Vec<PathBuf>,
        /// A file listing trusted public keys (as for `verify --trust`); repeatable.
        #[arg(long, value_name = "FILE")]
        trust: Vec<PathBuf>,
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

/// What `ledger check-proof` says of a frame proof that checked; `signed` the signature's words.
fn print_frame_check(c: &proof::CheckedFrame, signed: &str) {
    let (f, i) = (&c.frames_record, &c.input_record);
    println!(
        "ok: frame {} of {}{} has {}SHA-256 {}: it is in the Merkle root of frames record {}; records {} \
         and {} are included in the tree of {} records with head {}{signed}",
        c.index,
        c.input,
        c.input_sha256.as_deref().map(|s| format!(" (SHA-256 {s})")).unwrap_or_default(),
        if c.packet { "not been decoded (no view wanted it); its compressed packet has " } else { "" },
        c.sha256,
        f.seq,
        i.seq,
        f.seq,
        f.tree_size,
        f.root,
    );
    if !c.bound_by_content && c.input_sha256.is_some() {
        println!(
            "note: this frames record (written before frames.input_sha256) does not name its recording's \
             SHA-256: the frame is bound to the input record by the recording's name and by both records \
             being in one tree"
        );
    }
    if !c.index_proven {
        println!(
            "note: frames of this live recording were dropped, so the tree fixes the frame's hash and its \
             place among the committed frames, not its index: the sidecar (whose SHA-256 the record holds) \
             gives the index"
        );
    }
}

/// Runs `ledger …`.
pub fn run_ledger(a: LedgerArgs) -> Result<()> {
    match a.op {
        LedgerOp::Prove { ledger, record, input, frame, output, root } => {
            let p = match (record, input, frame) {
                (Some(n), _, _) => proof::prove(&ledger, n)?,
                (None, Some(input), Some(frame)) => proof::prove_frame(&ledger, &input, frame, root.as_deref())?,
                _ => return Err(Error::param("--record", "missing", "give --record N, or --input and --frame")),
            };
            let text = format!("{}\n", serde_json::to_string_pretty(&p).unwrap_or_default());
            match output {
                Some(file) => std::fs::write(&file, text)
                    .map_err(|e| Error::encode_from(file.clone(), "cannot write the proof", e))?,
                None => print!("{text}"),
            }
            Ok(())
        }
        LedgerOp::CheckProof { proof: file, public_key, trust } => {
            let trusted = trusted_keys(&public_key, &trust)?;
            let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
            let p: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| Error::decode(file.clone(), e.to_string()))?;
            let signed = |by: &Option<String>| match by {
                Some(fp) => format!(" and the checkpoint's signature verifies with trusted key {fp}"),
                None => "; integrity only: no trusted key given, the checkpoint's signature is not checked".into(),
            };
            if p.get("format").and_then(serde_json::Value::as_str) == Some(proof::FRAME_FORMAT) {
                let c = proof::check_frame(&p, &trusted).map_err(|reason| Error::decode(file.clone(), reason))?;
                print_frame_check(&c, &signed(&c.frames_record.signed_by));
                return Ok(());
            }
            let c = proof::check(&p, &trusted).map_err(|reason| Error::decode(file.clone(), reason))?;
            println!(
                "ok: record {} is included in the tree of {} records with head {}{}",
                c.seq,
                c.tree_size,
                c.root,
                signed(&c.signed_by)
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
                    l.append_json(Kind::Frame, json!({ "index": i, "part": k }))?;
                }
                let name = out.join(format!("out_{start:08}_{i:08}.bin"));
                l.publish(
                    &name,
                    format!("output {i} of session starting at {start}\n").as_bytes(),
                    Output::of_view("stress"),
                )?;
            }
            l.close()
        }
    }
}
