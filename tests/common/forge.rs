//! A forger for tamper tests: someone with write access to a ledger (but perhaps without its
//! signing key) who rewrites records and then reseals the file — sequence numbers, the hash
//! chain, every checkpoint's tree head, and signatures with whatever key the forger holds — so
//! that only what the trust model protects can catch the forgery. Written from docs/ledger.md,
//! not from the writer's code.

use ed25519_dalek::{Signer, SigningKey};
use sha2::{Digest, Sha256};
use std::path::Path;

/// One record as the forger sees it: its kind, time and body exactly as stored (raw JSON text).
#[derive(Debug, Clone)]
pub struct Raw {
    pub kind: String,
    pub time: String,
    pub body: String,
}

/// The lines of a ledger file (without newlines).
pub fn lines(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p).unwrap().lines().map(String::from).collect()
}

/// Writes lines, each with its newline.
pub fn write_lines(p: &Path, l: &[String]) {
    std::fs::write(p, l.iter().map(|s| format!("{s}\n")).collect::<String>()).unwrap();
}

/// Splits genuine lines into their kind, time and raw body text.
pub fn split(lines: &[String]) -> Vec<Raw> {
    lines
        .iter()
        .map(|line| {
            let cut = line.rfind(",\"hash\":\"").expect("a hash member");
            let canonical = format!("{}}}", &line[..cut]);
            let v: serde_json::Value = serde_json::from_str(&canonical).expect("JSON");
            let at = canonical.find(",\"body\":").expect("a body member") + 8;
            Raw {
                kind: v["kind"].as_str().unwrap().to_string(),
                time: v["time"].as_str().unwrap().to_string(),
                body: canonical[at..canonical.len() - 1].to_string(),
            }
        })
        .collect()
}

fn leaf(b: &[u8]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update([0u8]);
    h.update(b);
    h.finalize().into()
}

fn node(l: &[u8; 32], r: &[u8; 32]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update([1u8]);
    h.update(l);
    h.update(r);
    h.finalize().into()
}

/// RFC 9162 tree head.
pub fn mth(leaves: &[[u8; 32]]) -> [u8; 32] {
    match leaves.len() {
        0 => Sha256::digest([]).into(),
        1 => leaves[0],
        n => {
            let mut k = 1;
            while k * 2 < n {
                k *= 2;
            }
            node(&mth(&leaves[..k]), &mth(&leaves[k..]))
        }
    }
}

/// SHA-256 of a public key: its fingerprint.
pub fn fingerprint(key: &SigningKey) -> String {
    hex::encode(Sha256::digest(key.verifying_key().to_bytes()))
}

/// Reseals records: numbers them, chains them, recomputes every checkpoint (tree size, root,
/// `key_fingerprint` of `key` or null) and signs checkpoints with `key` when given.
pub fn reseal(recs: &[Raw], key: Option<&SigningKey>) -> Vec<String> {
    reseal_with(recs, key, |_, c| c)
}

/// [`reseal`], with `mangle(seq, canonical)` applied to each record's canonical text before it
/// is hashed (to write records that are not in canonical form but otherwise consistent).
pub fn reseal_with(recs: &[Raw], key: Option<&SigningKey>, mangle: impl Fn(u64, String) -> String) -> Vec<String> {
    let mut prev = "0".repeat(64);
    let mut leaves = Vec::new();
    let mut out = Vec::new();
    for (i, r) in recs.iter().enumerate() {
        let body = if r.kind == "checkpoint" {
            let fp = key.map(|k| format!("\"{}\"", fingerprint(k))).unwrap_or_else(|| "null".into());
            format!("{{\"key_fingerprint\":{fp},\"root\":\"{}\",\"tree_size\":{i}}}", hex::encode(mth(&leaves)))
        } else {
            r.body.clone()
        };
        let canonical = mangle(
            i as u64,
            format!(
                "{{\"seq\":{i},\"time\":{},\"kind\":\"{}\",\"prev\":\"{prev}\",\"body\":{body}}}",
                serde_json::Value::String(r.time.clone()),
                r.kind
            ),
        );
        let hash: [u8; 32] = Sha256::digest(canonical.as_bytes()).into();
        let mut line = format!("{},\"hash\":\"{}\"", &canonical[..canonical.len() - 1], hex::encode(hash));
        if let (Some(k), "checkpoint") = (key, r.kind.as_str()) {
            line.push_str(&format!(",\"sig\":\"{}\"", hex::encode(k.sign(&hash).to_bytes())));
        }
        line.push('}');
        leaves.push(leaf(canonical.as_bytes()));
        prev = hex::encode(hash);
        out.push(line);
    }
    out
}

/// A new random signing key (not written anywhere): the forger's own.
pub fn forger_key(seed: u8) -> SigningKey {
    SigningKey::from_bytes(&[seed; 32])
}

/// Reads a key written by `flat360 keygen`.
pub fn read_key(p: &Path) -> SigningKey {
    let b: [u8; 32] = hex::decode(std::fs::read_to_string(p).unwrap().trim()).unwrap().try_into().unwrap();
    SigningKey::from_bytes(&b)
}

/// The canonical bytes of a stored line (everything before `,"hash":"`, then `}`).
pub fn canonical(line: &str) -> String {
    format!("{}}}", &line[..line.rfind(",\"hash\":\"").expect("a hash member")])
}

/// Genuine lines kept byte for byte, followed by forged records chained to them (checkpoints
/// among `extra` get the right tree head, signed with `key` when given).
pub fn extend(genuine: &[String], extra: &[Raw], key: Option<&SigningKey>) -> Vec<String> {
    let mut leaves: Vec<[u8; 32]> = genuine.iter().map(|l| leaf(canonical(l).as_bytes())).collect();
    let mut prev = genuine
        .last()
        .map(|l| {
            let at = l.rfind(",\"hash\":\"").unwrap() + 9;
            l[at..at + 64].to_string()
        })
        .unwrap_or_else(|| "0".repeat(64));
    let mut out = genuine.to_vec();
    for r in extra {
        let i = out.len();
        let body = if r.kind == "checkpoint" {
            let fp = key.map(|k| format!("\"{}\"", fingerprint(k))).unwrap_or_else(|| "null".into());
            format!("{{\"key_fingerprint\":{fp},\"root\":\"{}\",\"tree_size\":{i}}}", hex::encode(mth(&leaves)))
        } else {
            r.body.clone()
        };
        let canonical = format!(
            "{{\"seq\":{i},\"time\":{},\"kind\":\"{}\",\"prev\":\"{prev}\",\"body\":{body}}}",
            serde_json::Value::String(r.time.clone()),
            r.kind
        );
        let hash: [u8; 32] = Sha256::digest(canonical.as_bytes()).into();
        let mut line = format!("{},\"hash\":\"{}\"", &canonical[..canonical.len() - 1], hex::encode(hash));
        if let (Some(k), "checkpoint") = (key, r.kind.as_str()) {
            line.push_str(&format!(",\"sig\":\"{}\"", hex::encode(k.sign(&hash).to_bytes())));
        }
        line.push('}');
        leaves.push(leaf(canonical.as_bytes()));
        prev = hex::encode(hash);
        out.push(line);
    }
    out
}

/// A forged record of `kind` with `body` (a JSON value, serialised canonically).
pub fn raw(kind: &str, body: serde_json::Value) -> Raw {
    Raw { kind: kind.into(), time: "2026-01-01T00:00:00.000Z".into(), body: body.to_string() }
}

/// Edits a raw body through serde_json (fine for bodies whose floats do not matter).
pub fn edit_body(r: &mut Raw, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_str(&r.body).unwrap();
    f(&mut v);
    r.body = v.to_string();
}

/// The body of a rotation record from `old` to `new`, endorsed (signed) by `signer`.
pub fn rotation_body(old: &SigningKey, new: &ed25519_dalek::VerifyingKey, signer: &SigningKey) -> serde_json::Value {
    let old_pub = hex::encode(old.verifying_key().to_bytes());
    let new_pub = hex::encode(new.to_bytes());
    let msg = format!("flat360-key-rotation-v1:{old_pub}:{new_pub}");
    serde_json::json!({
        "new_key_fingerprint": hex::encode(Sha256::digest(new.to_bytes())),
        "new_public_key": new_pub,
        "old_key_fingerprint": fingerprint(old),
        "old_public_key": old_pub,
        "signature": hex::encode(signer.sign(msg.as_bytes()).to_bytes()),
    })
}
