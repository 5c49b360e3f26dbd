//! The ledger's line format (docs/ledger.md). One record per line:
//!
//! ```text
//! {"seq":N,"time":"…Z","kind":"…","prev":"<64 hex>","body":{…},"hash":"<64 hex>"[,"sig":"<128 hex>"]}
//! ```
//!
//! The record's *canonical bytes* are the line with its trailing `,"hash":…` (and `,"sig":…`)
//! members removed and the closing brace kept. `hash` is the SHA-256 of the canonical bytes,
//! `prev` the previous record's `hash` (64 zeros for the first), `sig` an Ed25519 signature of
//! the 32 hash bytes. `body` is serialised with sorted keys and no whitespace.

use serde_json::Value;
use sha2::{Digest, Sha256};

/// The `prev` of the first record.
pub const GENESIS: &str = "0000000000000000000000000000000000000000000000000000000000000000";

const HASH_KEY: &str = ",\"hash\":\"";
const SIG_KEY: &str = "\",\"sig\":\"";

/// A parsed record.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Position in the ledger, from 0.
    pub seq: u64,
    /// UTC time of writing, RFC 3339.
    pub time: String,
    /// start, input, frame, output, extract, measure, error, recovery, checkpoint, stop, …
    pub kind: String,
    /// The previous record's hash (hex).
    pub prev: String,
    /// Kind-specific content.
    pub body: Value,
    /// SHA-256 of the canonical bytes (hex).
    pub hash: String,
    /// Ed25519 signature of the hash bytes (hex), if signed.
    pub sig: Option<String>,
    /// The canonical bytes.
    pub canonical: Vec<u8>,
}

/// Serialises a record; returns the line (without newline), its canonical bytes and hash.
pub fn encode(
    seq: u64,
    time: &str,
    kind: &str,
    prev: &str,
    body: &Value,
    sign: impl FnOnce(&[u8; 32]) -> Option<String>,
) -> (String, Vec<u8>, [u8; 32]) {
    let head = serde_json::json!(time).to_string();
    let kind_s = serde_json::json!(kind).to_string();
    let body_s = body.to_string();
    let prefix = format!("{{\"seq\":{seq},\"time\":{head},\"kind\":{kind_s},\"prev\":\"{prev}\",\"body\":{body_s}");
    let mut canonical = prefix.clone().into_bytes();
    canonical.push(b'}');
    let hash: [u8; 32] = Sha256::digest(&canonical).into();
    let mut line = prefix;
    line.push_str(HASH_KEY);
    line.push_str(&hex::encode(hash));
    if let Some(sig) = sign(&hash) {
        line.push_str(SIG_KEY);
        line.push_str(&sig);
    }
    line.push_str("\"}");
    (line, canonical, hash)
}

fn is_hex(s: &str, n: usize) -> bool {
    s.len() == n && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// Parses one line (without its newline). Errors say what is wrong, for `verify`.
pub fn parse(line: &str) -> Result<Record, String> {
    if !line.ends_with("\"}") {
        return Err("does not end with the hash member".into());
    }
    let n = line.len();
    // With a signature: …,"hash":"<64>","sig":"<128>"}
    let signed_len = HASH_KEY.len() + 64 + SIG_KEY.len() + 128 + 2;
    let plain_len = HASH_KEY.len() + 64 + 2;
    let (cut, hash, sig) = if n > signed_len
        && line.is_char_boundary(n - signed_len)
        && line[n - signed_len..].starts_with(HASH_KEY)
        && line[n - 130 - SIG_KEY.len()..].starts_with(SIG_KEY)
    {
        let at = n - signed_len;
        let hash = &line[at + HASH_KEY.len()..at + HASH_KEY.len() + 64];
        let sig = &line[n - 130..n - 2];
        (at, hash, Some(sig.to_string()))
    } else if n > plain_len && line.is_char_boundary(n - plain_len) && line[n - plain_len..].starts_with(HASH_KEY) {
        let at = n - plain_len;
        (at, &line[at + HASH_KEY.len()..n - 2], None)
    } else {
        return Err("malformed: no trailing hash member".into());
    };
    if !is_hex(hash, 64) || sig.as_deref().is_some_and(|s| !is_hex(s, 128)) {
        return Err("malformed hash or signature".into());
    }
    let mut canonical = line.as_bytes()[..cut].to_vec();
    canonical.push(b'}');
    let v: Value = serde_json::from_slice(&canonical).map_err(|e| format!("not JSON: {e}"))?;
    let obj = v.as_object().ok_or("not a JSON object")?;
    let keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    if keys.len() != 5 {
        return Err(format!("expected the members seq, time, kind, prev, body; found {}", keys.join(", ")));
    }
    let seq = obj.get("seq").and_then(Value::as_u64).ok_or("seq missing or not a whole number")?;
    let time = obj.get("time").and_then(Value::as_str).ok_or("time missing")?.to_string();
    let kind = obj.get("kind").and_then(Value::as_str).ok_or("kind missing")?.to_string();
    let prev = obj.get("prev").and_then(Value::as_str).ok_or("prev missing")?.to_string();
    let body = obj.get("body").cloned().ok_or("body missing")?;
    if !is_hex(&prev, 64) {
        return Err("prev is not a 64-digit hash".into());
    }
    if !body.is_object() {
        return Err("body is not an object".into());
    }
    Ok(Record { seq, time, kind, prev, body, hash: hash.to_string(), sig, canonical })
}

/// SHA-256 and size of a file, read in 1 MiB pieces (recordings can be many gigabytes).
pub fn sha256_file(path: &std::path::Path) -> std::io::Result<(String, u64)> {
    use std::io::Read;
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut size = 0u64;
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        size += n as u64;
    }
    Ok((hex::encode(h.finalize()), size))
}

/// SHA-256 of bytes, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_and_without_signature() {
        let body = serde_json::json!({"b": 1, "a": "x\ny", "hash": "not the record's"});
        for signed in [false, true] {
            let (line, canonical, hash) =
                encode(7, "2026-01-01T00:00:00.000Z", "input", GENESIS, &body, |_| signed.then(|| "ab".repeat(64)));
            let r = parse(&line).unwrap();
            assert_eq!(r.seq, 7);
            assert_eq!(r.canonical, canonical);
            assert_eq!(r.hash, hex::encode(hash));
            assert_eq!(r.sig.is_some(), signed);
            assert_eq!(sha256_hex(&r.canonical), r.hash);
            assert!(!line.contains('\n'));
        }
    }
}
