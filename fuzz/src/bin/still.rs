//! A still image's bytes (JPEG, PNG, TIFF headers and all): decoded, or refused.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        let _ = flat360::media::still::decode(data, std::path::Path::new("fuzz.img"));
    });
}
