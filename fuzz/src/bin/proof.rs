//! An inclusion proof file (any bytes): checked as `ledger check-proof` checks it.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        if let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) {
            let _ = flat360::provenance::proof::check(&v, &[]);
        }
    });
}
