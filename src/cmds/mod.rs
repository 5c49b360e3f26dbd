//! The command line: one module per verb. `main.rs` only parses arguments and calls
//! [`run`]; every verb returns a typed error that `main` prints as one line.

pub mod args;
pub mod calibrate;
pub mod cluster;
pub mod extract;
pub mod flatten;
pub mod ledger;
pub mod measure;
pub mod report;
pub mod run;
pub mod serve;
pub mod synth;

use crate::error::Result;
use clap::{Parser, Subcommand};

/// flat360: flattens 360° surveillance imagery into perspective views for forensic use.
#[derive(Debug, Parser)]
#[command(name = "flat360", version, about, long_about = None)]
pub struct Cli {
    /// Worker threads for remapping and rendering (0 = all cores).
    #[arg(long, global = true, default_value_t = 0)]
    pub threads: usize,
    /// Log format: human (default) or json.
    #[arg(long, global = true, value_name = "FORMAT", default_value = "human")]
    pub log_format: String,
    /// The verb.
    #[command(subcommand)]
    pub command: Command,
}

/// The verbs.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Flatten a 360° image into one view, or into all views of a configured camera.
    Flatten(flatten::FlattenArgs),
    /// Extract one frame of a recording, untouched and flattened, with its provenance.
    Extract(extract::ExtractArgs),
    /// Measure the height of a person or object from clicks on one image.
    Measure(Box<measure::MeasureArgs>),
    /// Find a fisheye camera's image circle(s), field of view, lens model and tilt.
    Calibrate(calibrate::CalibrateArgs),
    /// Verify a provenance ledger: chain, hashes, checkpoints, signatures, files.
    Verify(ledger::VerifyArgs),
    /// Create an Ed25519 signing key (FILE) and its public key (FILE.pub).
    Keygen(ledger::KeygenArgs),
    /// Write a report of a ledger for a court (PDF or HTML, with a CSV of every file).
    Report(report::ReportArgs),
    /// Inclusion proofs of single records.
    Ledger(ledger::LedgerArgs),
    /// The daemon: watch recorder folders and streams, flatten everything, record it.
    Run(run::RunArgs),
    /// Check a configuration file and report every problem with its line and field.
    CheckConfig(run::CheckConfigArgs),
    /// Per-camera counters of the running daemon.
    Status(run::StatusArgs),
    /// The examiner's workstation: a page on loopback to look around, measure and export.
    Serve(serve::ServeArgs),
    /// Render a synthetic room (floor, walls, poles, tripod) into any camera model.
    Synth(synth::SynthArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    if cli.threads > crate::config::MAX_THREADS {
        return Err(crate::Error::param(
            "--threads",
            cli.threads,
            format!("at most {} (0 = all cores)", crate::config::MAX_THREADS),
        ));
    }
    if cli.threads > 0 {
        crate::pipeline::bound_threads(cli.threads);
    }
    match cli.command {
        Command::Flatten(a) => flatten::run(a),
        Command::Measure(a) => measure::run(*a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Extract(a) => extract::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Verify(a) => ledger::run_verify(a),
        Command::Run(a) => run::run(a),
        Command::CheckConfig(a) => run::check_config(a),
        Command::Status(a) => run::status(a),
        Command::Keygen(a) => ledger::keygen(a),
        Command::Ledger(a) => ledger::run_ledger(a),
        Command::Report(a) => report::run(a),
        Command::Serve(a) => serve::run(a),
    }
}
