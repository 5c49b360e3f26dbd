//! A remap table's serialised form (the body of a cache file): read back, or refused.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        if let Some((&k, body)) = data.split_first() {
            let interp = flat360::remap::Interp::ALL[k as usize % flat360::remap::Interp::ALL.len()];
            let _ = flat360::remap::Lut::from_bytes(body, interp);
        }
    });
}
