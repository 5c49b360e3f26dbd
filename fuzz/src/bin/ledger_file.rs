//! A whole ledger file (any bytes): read and verified as `verify` and the daemon read it.
fn main() {
    let dir = std::env::temp_dir().join(format!("flat360-fuzz-ledger-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join("ledger.jsonl");
    afl::fuzz!(|data: &[u8]| {
        if std::fs::write(&path, data).is_ok() {
            let _ = flat360::provenance::read_records(&path);
            let opts = flat360::provenance::Options::default();
            let _ = flat360::provenance::verify(&path, &opts, None);
        }
    });
}
