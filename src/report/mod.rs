//! `flat360 report`: a human-readable account of everything a ledger records, for a court
//! and an opposing expert (SPEC §10) — the tool and its build, the verification result in
//! words, every input with its size and SHA-256, every processing step with its parameters
//! in plain words and units, the methods with references, every output with its hash and a
//! thumbnail, measurements with their uncertainty and its limits, and how to reproduce it
//! all. PDF (fonts embedded, text selectable) or one self-contained HTML file, with a CSV of
//! every file beside it.
//!
//! The report is made from the ledger alone, read through `provenance` (verification is
//! [`crate::provenance::verify`], never re-implemented here); files it names are read only
//! for pictures and frame lists and only when they still have their recorded SHA-256. The
//! output is deterministic: the same ledger and files give the same bytes (no clock is read;
//! the date is the ledger's own).
//!
//! In one direction, bottom up: `document` (the blocks both formats share), `case` (what the
//! records say), `describe` (parameters and methods in words), `verdict` (verification in
//! words), `thumbnail`, `csv`, `compose` (what the report says, in order), `pdf` and `html`
//! (layout); this file runs them.
//!
//! It never writes over the ledger or a file the ledger records, and never reports a failed
//! verification as passed: the first line then says, in red, that it failed and where.

mod case;
mod compose;
mod csv;
mod describe;
mod document;
mod html;
mod pdf;
mod thumbnail;
mod verdict;

pub use case::CaseFields;

use crate::error::{Error, Result};
use crate::provenance::{self, Reproducer};
use std::path::{Path, PathBuf};

/// The two formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// PDF (`.pdf`).
    Pdf,
    /// One HTML file (`.html`, `.htm`).
    Html,
}

impl Format {
    /// The format of a report file, from its extension.
    pub fn of(path: &Path) -> Option<Format> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("pdf") => Some(Format::Pdf),
            Some("html" | "htm") => Some(Format::Html),
            _ => None,
        }
    }
}

/// What to report on and how.
pub struct Request<'a> {
    /// The ledger.
    pub ledger: &'a Path,
    /// The report file (`.pdf`, `.html`); the CSV goes beside it.
    pub output: &'a Path,
    /// Title, examiner, case number.
    pub fields: CaseFields,
    /// What `verify` is to check (trusted keys, `--root`, open tail).
    pub verify: provenance::Options,
    /// The trusted keys' fingerprints and the files they came from, for the words.
    pub trusted: Vec<(String, String)>,
    /// Re-creates outputs for `--reproduce`.
    pub reproducer: Option<&'a dyn Reproducer>,
    /// Refuse (an error, nothing written) when verification fails.
    pub strict: bool,
    /// The report's own options as given (`--public-key …`), to print how to repeat it.
    pub verify_args: String,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct Written {
    /// The report.
    pub report: PathBuf,
    /// The CSV beside it.
    pub csv: PathBuf,
    /// True when verification passed.
    pub verified: bool,
    /// The verification headline.
    pub headline: String,
    /// Inputs and outputs described.
    pub inputs: usize,
    /// Outputs described.
    pub outputs: usize,
}

/// The CSV's path beside a report: `REPORT.csv`.
pub fn csv_path(report: &Path) -> PathBuf {
    report.with_extension("csv")
}

/// The program writing the report.
fn tool() -> String {
    format!(
        "{} {} (build {}, {}-{})",
        env!("CARGO_PKG_NAME"),
        env!("CARGO_PKG_VERSION"),
        env!("FLAT360_BUILD"),
        std::env::consts::ARCH,
        std::env::consts::OS
    )
}

/// True when `a` and `b` are the same existing file, or the same path.
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => provenance::absolute(a) == provenance::absolute(b),
    }
}

/// Verifies the ledger, writes the report and the CSV beside it.
pub fn write(req: &Request) -> Result<Written> {
    let format = Format::of(req.output).ok_or_else(|| {
        Error::param("--output", req.output.display(), "the report's extension must be .pdf or .html")
    })?;
    let csv_file = csv_path(req.output);
    // Verification first: with --strict a failure writes nothing.
    let result = provenance::verify(req.ledger, &req.verify, req.reproducer).map_err(|e| e.to_string());
    if let (Err(e), true) = (&result, req.strict) {
        return Err(Error::decode(
            req.ledger.to_path_buf(),
            format!("verification failed, no report written (--strict): {}", e.replace('\n', " ")),
        ));
    }
    let bytes = std::fs::read(req.ledger).map_err(|e| Error::io(req.ledger, e))?;
    let ledger = compose::LedgerFile {
        path: req.ledger.display().to_string(),
        size: bytes.len() as u64,
        sha256: provenance::record::sha256_hex(&bytes),
    };
    drop(bytes);
    let (records, unread) = case::read_lenient(req.ledger).map_err(|e| Error::decode(req.ledger.to_path_buf(), e))?;
    let evidence = case::Evidence::new(req.ledger, req.verify.root.as_deref());
    let case = case::gather(&records, unread, &evidence);
    drop(records);
    for target in [req.output, csv_file.as_path()] {
        refuse_evidence(target, req.ledger, &case, &evidence)?;
    }
    let asked = verdict::Asked { trusted: req.trusted.clone(), reproduce: req.reproducer.is_some() };
    let verdict = verdict::words(&result, &asked);
    let table = csv::table(&case);
    let ctx = compose::Context {
        fields: req.fields.clone(),
        ledger,
        verdict: verdict.clone(),
        tool: tool(),
        report: req.output.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        csv: (
            csv_file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            provenance::record::sha256_hex(table.as_bytes()),
        ),
        trusted: req.trusted.clone(),
        verify_args: req.verify_args.clone(),
    };
    let doc = compose::document(&case, &ctx, &evidence);
    let bytes = match format {
        Format::Pdf => pdf::render(&doc, &tool())?,
        Format::Html => html::render(&doc, &tool()),
    };
    crate::media::still::write_atomic(&csv_file, table.as_bytes())?;
    crate::media::still::write_atomic(req.output, &bytes)?;
    Ok(Written {
        report: req.output.to_path_buf(),
        csv: csv_file,
        verified: verdict.passed,
        headline: verdict.headline,
        inputs: case.inputs.len(),
        outputs: case.outputs.len(),
    })
}

/// Refuses to write `target` over the ledger or over a file the ledger records.
fn refuse_evidence(target: &Path, ledger: &Path, c: &case::Case, evidence: &case::Evidence) -> Result<()> {
    let refuse = |what: &str| {
        Err(Error::param(
            "--output",
            target.display(),
            format!("would overwrite {what}; a report is written beside the evidence, never over it"),
        ))
    };
    if same_file(target, ledger) {
        return refuse("the ledger");
    }
    if !target.exists() {
        return Ok(());
    }
    let recorded = c
        .inputs
        .iter()
        .filter_map(|i| i.recorded.as_deref())
        .chain(c.outputs.iter().filter_map(|o| o.recorded.as_deref()));
    for p in recorded {
        if same_file(target, &evidence.locate(p)) {
            return refuse(&format!("{}, which the ledger records", p.display()));
        }
    }
    Ok(())
}
