//! A frames sidecar (any text): parsed, or refused.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        if let Ok(text) = std::str::from_utf8(data) {
            let _ = flat360::provenance::frames::parse_sidecar(text);
        }
    });
}
