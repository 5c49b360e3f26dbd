//! `flat360 report`: the ledger as a report for a court and an opposing expert (PDF or HTML,
//! with a CSV of every file beside it). Wiring only: the report is `crate::report`'s.

use super::ledger::trusted_keys;
use crate::error::Result;
use crate::provenance::{keys, Options};
use crate::report::{self, CaseFields, Request};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The ledger (JSON Lines).
    pub ledger: PathBuf,
    /// The report: REPORT.pdf or REPORT.html (a CSV of every file goes to REPORT.csv).
    #[arg(short, long, value_name = "REPORT")]
    pub output: PathBuf,
    /// A trusted public key (FILE.pub from `keygen`); repeatable. With one, the report states
    /// whether the ledger is authentic and gives the key's fingerprint.
    #[arg(long, value_name = "FILE")]
    pub public_key: Vec<PathBuf>,
    /// A file listing trusted public keys (as for `verify --trust`); repeatable.
    #[arg(long, value_name = "FILE")]
    pub trust: Vec<PathBuf>,
    /// The report's title.
    #[arg(long, value_name = "TEXT")]
    pub title: Option<String>,
    /// The examiner's name.
    #[arg(long, value_name = "NAME")]
    pub examiner: Option<String>,
    /// The case number.
    #[arg(long, value_name = "TEXT")]
    pub case_number: Option<String>,
    /// Refuse to write a report when verification fails (non-zero exit, one line).
    #[arg(long)]
    pub strict: bool,
    /// Re-create every output from its recipe and compare bytes, and say so in the report.
    #[arg(long)]
    pub reproduce: bool,
    /// Accept records after the last checkpoint signed by a trusted key (a ledger still being
    /// written); the report counts them as an open tail.
    #[arg(long)]
    pub allow_open_tail: bool,
    /// Look up files recorded outside the ledger's folder under DIR (as for `verify`).
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
}

/// Runs `report`.
pub fn run(a: ReportArgs) -> Result<()> {
    let trusted = trusted_keys(&a.public_key, &a.trust)?;
    let files: Vec<String> = a
        .public_key
        .iter()
        .map(|p| p.display().to_string())
        .chain(a.trust.iter().flat_map(|t| {
            std::iter::repeat_n(t.display().to_string(), keys::read_trust_file(t).map_or(0, |k| k.len()))
        }))
        .collect();
    let fingerprints: Vec<(String, String)> =
        trusted.iter().zip(files).map(|(k, f)| (keys::fingerprint(k), f)).collect();
    let mut args = String::new();
    for p in &a.public_key {
        args.push_str(&format!(" --public-key {}", p.display()));
    }
    for t in &a.trust {
        args.push_str(&format!(" --trust {}", t.display()));
    }
    if let Some(r) = &a.root {
        args.push_str(&format!(" --root {}", r.display()));
    }
    if a.allow_open_tail {
        args.push_str(" --allow-open-tail");
    }
    if a.reproduce {
        args.push_str(" --reproduce");
    }
    let reproduce = crate::pipeline::reproduce::output_bytes;
    let req = Request {
        ledger: &a.ledger,
        output: &a.output,
        fields: CaseFields { title: a.title.clone(), examiner: a.examiner.clone(), case_number: a.case_number.clone() },
        verify: Options {
            trusted,
            retained_checkpoint: None,
            allow_open_tail: a.allow_open_tail,
            skip_files: false,
            root: a.root.clone(),
        },
        trusted: fingerprints,
        reproducer: if a.reproduce { Some(&reproduce) } else { None },
        strict: a.strict,
        verify_args: args,
    };
    let w = report::write(&req)?;
    println!("report: {} ({} inputs, {} outputs)", w.report.display(), w.inputs, w.outputs);
    println!("every file: {}", w.csv.display());
    println!("{}", if w.verified { w.headline } else { format!("warning: {}", w.headline) });
    Ok(())
}
