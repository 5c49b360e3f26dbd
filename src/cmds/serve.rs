//! `flat360 serve`: the examiner's workstation in the browser (SPEC §9). Wiring only: the
//! server is `crate::serve`'s.

use crate::error::Result;
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;

/// Arguments of `serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The configuration file (cameras and their watch folders).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// Address to listen on (loopback by default; port 0 picks a free port).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8360")]
    pub listen: SocketAddr,
    /// The case folder: exports, their ledger, the case report, bookmarks (default: ./case).
    #[arg(long, value_name = "DIR", default_value = "case")]
    pub case: PathBuf,
    /// Sign the case ledger's checkpoints with this Ed25519 key.
    #[arg(long, value_name = "KEY")]
    pub signing_key: Option<PathBuf>,
}

/// Runs `serve`.
pub fn run(a: ServeArgs) -> Result<()> {
    crate::serve::run(crate::serve::Options {
        config: a.config,
        listen: a.listen,
        case: a.case,
        signing_key: a.signing_key,
    })
}
