//! The ledger's line format (docs/ledger.md). One record per line:
//!
//! ```text
//! {"seq":N,"time":"…Z","kind":"…","prev":"<64 hex>","body":{…},"hash":"<64 hex>"[,"sig":"<128 hex>"]}
//! ```
//!
//! The record's *canonical bytes* are the line with its trailing `,"hash":…` (and `,"sig":…`)
//! members removed and the closing brace kept. `hash` is the SHA-256 of the canonical bytes,
//! `prev` the previous record's `hash` (64 zeros for the first), `sig` an Ed25519 signature of
//! the 32 hash bytes.
//!
//! A line is accepted only in the **canonical form** the writer produces — the one
//! [`encode`] gives for the line's own content (members in the order above, no whitespace,
//! object keys sorted by their UTF-8 bytes at every depth, serde_json's number and string
//! formatting, `time` as `YYYY-MM-DDTHH:MM:SS.mmmZ`, lower-case hex): [`parse`] reads the
//! line exactly and compares it with that encoding byte for byte. So there is one way to
//! write each record, and a verifier written from docs/ledger.md agrees with this one.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};

/// The `prev` of the first record.
pub const GENESIS: &str = "0000000000000000000000000000000000000000000000000000000000000000";

const HASH_KEY: &str = ",\"hash\":\"";
const SIG_KEY: &str = "\",\"sig\":\"";

/// Every kind of record (a closed set: a line of any other kind is rejected). The names are
/// the `kind` strings of the ledger; docs/ledger.md describes each body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// A writer opened the ledger: the program's identity and the signing key.
    Start,
    /// An input file's path, size and SHA-256.
    Input,
    /// A decoded frame's pixels' SHA-256.
    Frame,
    /// A written output file with its parameters and recipe.
    Output,
    /// `flat360 extract`: which frame of which recording was asked for.
    Extract,
    /// A height measurement with its clicks, reference and result.
    Measure,
    /// A command that failed on an input.
    Error,
    /// What a writer found and did after an unclean end.
    Recovery,
    /// Outputs the daemon deleted past their retention.
    Retired,
    /// A watched file whose content was processed before under another name.
    Duplicate,
    /// A watched file found with other content than it was recorded with (a recorder that
    /// overwrites, a file that grew): the earlier version's records stand, its file is gone.
    Superseded,
    /// A watched file processed completely.
    Processed,
    /// A watched file that could not be processed.
    Failed,
    /// A watched file cut short by shutdown or reload.
    Interrupted,
    /// A stream session began.
    Connect,
    /// A stream dropped; reconnecting.
    Gap,
    /// A stream session ended.
    Disconnect,
    /// The daemon reloaded its configuration.
    Reload,
    /// The configuration file's SHA-256.
    Config,
    /// A video run's totals.
    Summary,
    /// A new signing key, endorsed by the previous one.
    Rotation,
    /// A Merkle tree head over every record before it, signed when a key is configured.
    Checkpoint,
    /// The writer closed cleanly.
    Stop,
}

impl Kind {
    /// Every kind, in the order of docs/ledger.md.
    pub const ALL: [Kind; 23] = [
        Kind::Start,
        Kind::Input,
        Kind::Frame,
        Kind::Output,
        Kind::Extract,
        Kind::Measure,
        Kind::Error,
        Kind::Recovery,
        Kind::Retired,
        Kind::Duplicate,
        Kind::Superseded,
        Kind::Processed,
        Kind::Failed,
        Kind::Interrupted,
        Kind::Connect,
        Kind::Gap,
        Kind::Disconnect,
        Kind::Reload,
        Kind::Config,
        Kind::Summary,
        Kind::Rotation,
        Kind::Checkpoint,
        Kind::Stop,
    ];

    /// The name written in the ledger (the serde name).
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Start => "start",
            Kind::Input => "input",
            Kind::Frame => "frame",
            Kind::Output => "output",
            Kind::Extract => "extract",
            Kind::Measure => "measure",
            Kind::Error => "error",
            Kind::Recovery => "recovery",
            Kind::Retired => "retired",
            Kind::Duplicate => "duplicate",
            Kind::Superseded => "superseded",
            Kind::Processed => "processed",
            Kind::Failed => "failed",
            Kind::Interrupted => "interrupted",
            Kind::Connect => "connect",
            Kind::Gap => "gap",
            Kind::Disconnect => "disconnect",
            Kind::Reload => "reload",
            Kind::Config => "config",
            Kind::Summary => "summary",
            Kind::Rotation => "rotation",
            Kind::Checkpoint => "checkpoint",
            Kind::Stop => "stop",
        }
    }

    /// The kind of a name, if it is one.
    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.as_str() == name)
    }

    /// Kinds only the ledger itself writes (opening, closing, checkpoints, key rotation,
    /// recovery): producers cannot append them.
    pub fn is_writer_managed(self) -> bool {
        matches!(self, Kind::Start | Kind::Stop | Kind::Checkpoint | Kind::Rotation | Kind::Recovery)
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Kind, String> {
        Kind::from_name(s).ok_or_else(|| format!("unknown record kind {s:?}"))
    }
}

impl TryFrom<&str> for Kind {
    type Error = String;
    fn try_from(s: &str) -> Result<Kind, String> {
        s.parse()
    }
}

impl PartialEq<&str> for Kind {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

/// A parsed record.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Position in the ledger, from 0.
    pub seq: u64,
    /// UTC time of writing, RFC 3339 with milliseconds.
    pub time: String,
    /// The kind's name as stored (always one of [`Kind`]'s names; see [`Record::kind`]).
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
    /// The line exactly as stored (without its newline): what proofs carry.
    pub line: String,
    tag: Kind,
}

impl Record {
    /// The record's kind.
    pub fn kind(&self) -> Kind {
        self.tag
    }

    /// The 32 bytes of `hash`.
    pub fn hash_bytes(&self) -> [u8; 32] {
        let mut out = [0u8; 32];
        // `parse` checked that `hash` is 64 hex digits.
        if let Ok(b) = hex::decode(&self.hash) {
            if b.len() == 32 {
                out.copy_from_slice(&b);
            }
        }
        out
    }
}

/// Everything before `,"hash"`: the canonical bytes without their closing brace.
fn prefix(seq: u64, time: &str, kind: Kind, prev: &str, body: &Value) -> String {
    let time_s = Value::String(time.to_string()).to_string();
    let kind_s = serde_json::to_string(&kind).unwrap_or_default();
    format!("{{\"seq\":{seq},\"time\":{time_s},\"kind\":{kind_s},\"prev\":\"{prev}\",\"body\":{body}")
}

/// Serialises a record; returns the line (without newline), its canonical bytes and hash.
pub fn encode(
    seq: u64,
    time: &str,
    kind: Kind,
    prev: &str,
    body: &Value,
    sign: impl FnOnce(&[u8; 32]) -> Option<String>,
) -> (String, Vec<u8>, [u8; 32]) {
    let prefix = prefix(seq, time, kind, prev, body);
    let mut canonical = prefix.clone().into_bytes();
    canonical.push(b'}');
    let hash: [u8; 32] = Sha256::digest(&canonical).into();
    let line = with_hash(prefix, &hex::encode(hash), sign(&hash).as_deref());
    (line, canonical, hash)
}

fn with_hash(mut prefix: String, hash: &str, sig: Option<&str>) -> String {
    prefix.push_str(HASH_KEY);
    prefix.push_str(hash);
    if let Some(sig) = sig {
        prefix.push_str(SIG_KEY);
        prefix.push_str(sig);
    }
    prefix.push_str("\"}");
    prefix
}

/// True for `n` lower-case hex digits.
pub fn is_hex(s: &str, n: usize) -> bool {
    s.len() == n && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// True for `YYYY-MM-DDTHH:MM:SS.mmmZ` (digits where the pattern has them).
pub fn is_time(s: &str) -> bool {
    const PATTERN: &[u8] = b"dddd-dd-ddTdd:dd:dd.dddZ";
    s.len() == PATTERN.len()
        && s.bytes().zip(PATTERN).all(|(c, p)| if *p == b'd' { c.is_ascii_digit() } else { c == *p })
}

/// Parses one line given as bytes (without its newline): UTF-8 first, then [`parse`].
pub fn parse_bytes(line: &[u8]) -> Result<Record, String> {
    let text = std::str::from_utf8(line).map_err(|e| format!("not UTF-8 (byte {})", e.valid_up_to()))?;
    parse(text)
}

/// Parses one line (without its newline) and checks it is in canonical form. Errors say what
/// is wrong, for `verify`; any input gives a record or an error, never a panic.
pub fn parse(line: &str) -> Result<Record, String> {
    let v = super::json::parse(line)?;
    let Value::Object(obj) = &v else { return Err("not a JSON object".into()) };
    for k in obj.keys() {
        if !matches!(k.as_str(), "seq" | "time" | "kind" | "prev" | "body" | "hash" | "sig") {
            return Err(format!("unexpected member {k:?}"));
        }
    }
    let member = |k: &str| obj.get(k).ok_or_else(|| format!("member {k:?} missing"));
    let seq = member("seq")?.as_u64().ok_or("seq is not a whole number")?;
    let time = member("time")?.as_str().ok_or("time is not a string")?;
    if !is_time(time) {
        return Err(format!("time {time:?} is not YYYY-MM-DDTHH:MM:SS.mmmZ"));
    }
    let kind_name = member("kind")?.as_str().ok_or("kind is not a string")?;
    let tag = Kind::from_name(kind_name).ok_or_else(|| format!("unknown record kind {kind_name:?}"))?;
    let prev = member("prev")?.as_str().ok_or("prev is not a string")?;
    if !is_hex(prev, 64) {
        return Err("prev is not 64 lower-case hex digits".into());
    }
    let body = member("body")?;
    if !body.is_object() {
        return Err("body is not an object".into());
    }
    let hash = member("hash")?.as_str().ok_or("hash is not a string")?;
    if !is_hex(hash, 64) {
        return Err("hash is not 64 lower-case hex digits".into());
    }
    let sig = match obj.get("sig") {
        None => None,
        Some(s) => {
            let s = s.as_str().ok_or("sig is not a string")?;
            if !is_hex(s, 128) {
                return Err("sig is not 128 lower-case hex digits".into());
            }
            Some(s.to_string())
        }
    };
    let prefix = prefix(seq, time, tag, prev, body);
    let mut canonical = prefix.clone().into_bytes();
    canonical.push(b'}');
    let expected = with_hash(prefix, hash, sig.as_deref());
    if expected != line {
        let at = expected.bytes().zip(line.bytes()).take_while(|(a, b)| a == b).count();
        return Err(format!(
            "not in canonical form (docs/ledger.md, \"Canonical form\"): first difference at byte {at}"
        ));
    }
    Ok(Record {
        seq,
        time: time.to_string(),
        kind: kind_name.to_string(),
        prev: prev.to_string(),
        body: body.clone(),
        hash: hash.to_string(),
        sig,
        canonical,
        line: line.to_string(),
        tag,
    })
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
        h.update(buf.get(..n).unwrap_or_default());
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

    const T: &str = "2026-01-01T00:00:00.000Z";

    #[test]
    fn round_trip_with_and_without_signature() {
        let body = serde_json::json!({"b": 1, "a": "x\ny", "hash": "not the record's", "f": [0.1, -0.0, 1e-7]});
        for signed in [false, true] {
            let (line, canonical, hash) =
                encode(7, T, Kind::Input, GENESIS, &body, |_| signed.then(|| "ab".repeat(64)));
            let r = parse(&line).unwrap();
            assert_eq!(r.seq, 7);
            assert_eq!(r.kind(), Kind::Input);
            assert_eq!(r.kind, "input");
            assert_eq!(r.canonical, canonical);
            assert_eq!(r.line, line);
            assert_eq!(r.hash, hex::encode(hash));
            assert_eq!(r.hash_bytes(), hash);
            assert_eq!(r.sig.is_some(), signed);
            assert_eq!(sha256_hex(&r.canonical), r.hash);
            assert!(!line.contains('\n'));
        }
    }

    #[test]
    fn kinds_are_a_closed_set_named_as_serde_names_them() {
        for k in Kind::ALL {
            assert_eq!(serde_json::to_value(k).unwrap(), Value::String(k.as_str().into()));
            assert_eq!(serde_json::from_value::<Kind>(Value::String(k.as_str().into())).unwrap(), k);
            assert_eq!(Kind::from_name(k.as_str()), Some(k));
        }
        assert_eq!(Kind::from_name("inputs"), None);
    }

    #[test]
    fn a_character_straddling_the_hash_and_signature_is_an_error_not_a_panic() {
        let (line, _, _) = encode(5, T, Kind::Checkpoint, GENESIS, &serde_json::json!({}), |_| Some("cd".repeat(64)));
        let at = line.find("\",\"sig\":\"").unwrap();
        let crafted = format!("{}é{}", &line[..at - 1], &line[at + 1..]);
        assert!(parse(&crafted).is_err());
        for cut in 0..line.len() {
            for bad in ["é", "€", "😀", "\"", "\\", "}", " "] {
                if line.is_char_boundary(cut) {
                    let s = format!("{}{bad}{}", &line[..cut], line.get(cut + 1..).unwrap_or(""));
                    assert!(parse(&s).is_err() || s == line, "{s}");
                }
            }
            assert!(parse_bytes(&line.as_bytes()[..cut]).is_err());
        }
    }

    #[test]
    fn only_the_canonical_form_is_accepted() {
        let body = serde_json::json!({"a": 1, "b": [1.5, "é"]});
        let (line, _, _) = encode(0, T, Kind::Frame, GENESIS, &body, |_| None);
        assert!(parse(&line).is_ok());
        for (from, to) in [
            ("\"body\":{", "\"body\": {"),
            ("{\"a\":1,\"b\":[1.5,\"é\"]}", "{\"b\":[1.5,\"é\"],\"a\":1}"),
            ("1.5", "1.50"),
            ("1.5", "15e-1"),
            ("\"é\"", "\"\\u00e9\""),
            ("\"frame\"", "\"fram\\u0065\""),
            ("\"seq\":0", "\"seq\":-0"),
            (".000Z", "Z"),
        ] {
            let bad = line.replacen(from, to, 1);
            assert_ne!(bad, line, "{from}");
            assert!(parse(&bad).is_err(), "{bad}");
        }
    }
}
