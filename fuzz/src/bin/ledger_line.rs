//! A ledger line (any bytes): parsed as a record, never a panic.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        let _ = flat360::provenance::record::parse_bytes(data);
    });
}
