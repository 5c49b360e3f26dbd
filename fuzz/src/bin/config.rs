//! A configuration file (any text): parsed and validated, and every problem listed.
fn main() {
    afl::fuzz!(|data: &[u8]| {
        if let Ok(text) = std::str::from_utf8(data) {
            let p = std::path::Path::new("fuzz.toml");
            let _ = flat360::config::Config::parse(text, p);
            let _ = flat360::config::Config::problems(text, p);
        }
    });
}
