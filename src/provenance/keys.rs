//! Ed25519 signing keys as small text files: the secret seed (64 hex digits, mode 0600) in
//! FILE and the public key (64 hex digits) in FILE.pub; trust files listing public keys; and
//! key rotation certificates in FILE.rotation.
//!
//! **Rotation.** `flat360 keygen --rotate OLD NEW` makes a new key NEW and, with OLD's secret,
//! signs the statement `flat360-key-rotation-v1:<old public key hex>:<new public key hex>`
//! (ASCII). The certificate goes to NEW.rotation (JSON Lines, oldest first, carrying OLD's own
//! certificates before it, so a chain k1 → k2 → k3 travels with k3). Reading a signing key
//! also reads its certificates; when a writer opens a ledger last signed by an older key of
//! that chain, it records the chain in `rotation` records (docs/ledger.md). The old key is
//! needed once, when the new key is made — never by the writer.

use crate::error::{Error, Result};
use ed25519_dalek::{Signature, Signer, SigningKey, Verifier, VerifyingKey};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The public key file beside a secret key file.
pub fn public_path(secret: &Path) -> PathBuf {
    let mut s = secret.as_os_str().to_owned();
    s.push(".pub");
    PathBuf::from(s)
}

/// Creates a new key pair; refuses to overwrite an existing key.
pub fn generate(path: &Path) -> Result<VerifyingKey> {
    if path.exists() {
        return Err(Error::param("FILE", path.display(), "already exists; flat360 never overwrites a key"));
    }
    let mut seed = [0u8; 32];
    getrandom::getrandom(&mut seed)
        .map_err(|e| Error::system("randomness for a key", std::io::Error::other(e.to_string())))?;
    let key = SigningKey::from_bytes(&seed);
    write_private(path, &format!("{}\n", hex::encode(seed)))?;
    let public = key.verifying_key();
    let pub_path = public_path(path);
    std::fs::write(&pub_path, format!("{}\n", hex::encode(public.to_bytes()))).map_err(|e| Error::io(&pub_path, e))?;
    Ok(public)
}

#[cfg(unix)]
fn write_private(path: &Path, text: &str) -> Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    f.write_all(text.as_bytes()).and_then(|_| f.sync_all()).map_err(|e| Error::io(path, e))
}

#[cfg(not(unix))]
fn write_private(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

fn read_hex32(path: &Path, what: &str) -> Result<[u8; 32]> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bytes = hex::decode(text.trim())
        .map_err(|_| Error::decode(path.to_path_buf(), format!("not a flat360 {what} (64 hex digits)")))?;
    bytes.try_into().map_err(|_| Error::decode(path.to_path_buf(), format!("not a flat360 {what} (64 hex digits)")))
}

/// A signing key with the rotation certificates that travel with it (FILE.rotation): what a
/// ledger writer signs with, and how it finds the chain from the key a ledger was last signed
/// with ([`LedgerKey::rotation_chain`]). It dereferences to the Ed25519 key.
#[derive(Clone)]
pub struct LedgerKey {
    key: SigningKey,
    rotations: Vec<Rotation>,
}

impl LedgerKey {
    /// A key without certificates.
    pub fn new(key: SigningKey) -> LedgerKey {
        LedgerKey { key, rotations: Vec::new() }
    }

    /// The certificates leading from the key with fingerprint `from` to this one, oldest
    /// first (an empty chain when `from` is this key's own fingerprint).
    pub fn rotation_chain(&self, from: &str) -> Option<Vec<Rotation>> {
        let mut chain = Vec::new();
        let mut at = self.key.verifying_key();
        while fingerprint(&at) != from {
            let step = self.rotations.iter().find(|c| c.new == at)?;
            if chain.len() > self.rotations.len() {
                return None;
            }
            chain.push(step.clone());
            at = step.old;
        }
        chain.reverse();
        Some(chain)
    }
}

impl std::ops::Deref for LedgerKey {
    type Target = SigningKey;
    fn deref(&self) -> &SigningKey {
        &self.key
    }
}

impl std::fmt::Debug for LedgerKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LedgerKey({}, {} rotations)", fingerprint(&self.key.verifying_key()), self.rotations.len())
    }
}

/// Reads a secret key written by [`generate`], with the rotation certificates beside it
/// (FILE.rotation).
pub fn read_signing(path: &Path) -> Result<LedgerKey> {
    let key = SigningKey::from_bytes(&read_hex32(path, "signing key")?);
    let rotations = read_rotations(&rotation_path(path))?;
    if let Some(last) = rotations.last() {
        if last.new != key.verifying_key() {
            return Err(Error::decode(rotation_path(path), "the last rotation certificate does not name this key"));
        }
    }
    Ok(LedgerKey { key, rotations })
}

/// Reads a public key (FILE.pub).
pub fn read_verifying(path: &Path) -> Result<VerifyingKey> {
    VerifyingKey::from_bytes(&read_hex32(path, "public key")?)
        .map_err(|_| Error::decode(path.to_path_buf(), "not a valid Ed25519 public key"))
}

/// A public key from 64 hex digits.
pub fn verifying_from_hex(s: &str) -> Option<VerifyingKey> {
    let b: [u8; 32] = hex::decode(s).ok()?.try_into().ok()?;
    VerifyingKey::from_bytes(&b).ok()
}

/// Reads a trust file: one public key (64 hex digits, as in FILE.pub) per line, optionally
/// followed by white space and a label; blank lines and lines starting with `#` are skipped.
pub fn read_trust_file(path: &Path) -> Result<Vec<VerifyingKey>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut keys = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let first = line.split_whitespace().next().unwrap_or("");
        let key = verifying_from_hex(first).ok_or_else(|| {
            Error::decode(path.to_path_buf(), format!("line {}: not an Ed25519 public key (64 hex digits)", i + 1))
        })?;
        keys.push(key);
    }
    Ok(keys)
}

/// A key rotation certificate: the old key's signature of [`rotation_message`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rotation {
    /// The key being replaced.
    pub old: VerifyingKey,
    /// Its successor.
    pub new: VerifyingKey,
    /// The old key's Ed25519 signature of the rotation message (128 hex digits).
    pub signature: String,
}

/// The statement a rotation certificate signs.
pub fn rotation_message(old: &VerifyingKey, new: &VerifyingKey) -> Vec<u8> {
    format!("flat360-key-rotation-v1:{}:{}", hex::encode(old.to_bytes()), hex::encode(new.to_bytes())).into_bytes()
}

impl Rotation {
    /// `old` endorses `new`.
    pub fn sign(old: &SigningKey, new: &VerifyingKey) -> Rotation {
        let old_pub = old.verifying_key();
        Rotation { old: old_pub, new: *new, signature: sign(old, &rotation_message(&old_pub, new)) }
    }

    /// True when the signature is the old key's.
    pub fn is_valid(&self) -> bool {
        verify(&self.old, &rotation_message(&self.old, &self.new), &self.signature)
    }

    /// The body of the ledger's `rotation` record (also a line of FILE.rotation).
    pub fn body(&self) -> super::body::Rotation {
        super::body::Rotation {
            new_key_fingerprint: fingerprint(&self.new),
            new_public_key: hex::encode(self.new.to_bytes()),
            old_key_fingerprint: fingerprint(&self.old),
            old_public_key: hex::encode(self.old.to_bytes()),
            signature: self.signature.clone(),
        }
    }

    /// The certificate as one line of FILE.rotation (members sorted, as in the ledger).
    pub fn line(&self) -> String {
        serde_json::to_value(self.body()).map(|v| v.to_string()).unwrap_or_default()
    }

    /// Reads a certificate from a rotation record's body (or a line of FILE.rotation), checking
    /// that the fingerprints name the keys. The signature is not checked here: see
    /// [`Rotation::is_valid`].
    pub fn from_body(b: &serde_json::Value) -> std::result::Result<Rotation, String> {
        let Some(obj) = b.as_object() else { return Err("not an object".into()) };
        let mut names: Vec<&str> = obj.keys().map(String::as_str).collect();
        names.sort_unstable();
        if names != ["new_key_fingerprint", "new_public_key", "old_key_fingerprint", "old_public_key", "signature"] {
            return Err(format!("expected new_key_fingerprint, new_public_key, old_key_fingerprint, old_public_key and signature; found {}", names.join(", ")));
        }
        let text = |k: &str| b.get(k).and_then(|v| v.as_str()).ok_or_else(|| format!("{k} is not a string"));
        let old = verifying_from_hex(text("old_public_key")?).ok_or("old_public_key is not an Ed25519 public key")?;
        let new = verifying_from_hex(text("new_public_key")?).ok_or("new_public_key is not an Ed25519 public key")?;
        if text("old_key_fingerprint")? != fingerprint(&old) || text("new_key_fingerprint")? != fingerprint(&new) {
            return Err("a key fingerprint does not match its public key".into());
        }
        let signature = text("signature")?.to_string();
        if !super::record::is_hex(&signature, 128) {
            return Err("signature is not 128 lower-case hex digits".into());
        }
        Ok(Rotation { old, new, signature })
    }
}

/// The rotation certificates file beside a secret key file.
pub fn rotation_path(secret: &Path) -> PathBuf {
    let mut s = secret.as_os_str().to_owned();
    s.push(".rotation");
    PathBuf::from(s)
}

/// Reads FILE.rotation (absent: no certificates). Each must verify and each must continue
/// the one before it.
pub fn read_rotations(path: &Path) -> Result<Vec<Rotation>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(path, e)),
    };
    let mut out: Vec<Rotation> = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let bad = |why: String| Error::decode(path.to_path_buf(), format!("line {}: {why}", i + 1));
        let v = super::json::parse(line.trim()).map_err(bad)?;
        let r = Rotation::from_body(&v).map_err(bad)?;
        if !r.is_valid() {
            return Err(bad("the old key's signature does not verify".into()));
        }
        if out.last().is_some_and(|p| p.new != r.old) {
            return Err(bad("does not continue the certificate before it".into()));
        }
        out.push(r);
    }
    Ok(out)
}

/// Makes a new key at `path` that `old` (a secret key file) endorses: FILE, FILE.pub and
/// FILE.rotation (OLD's certificates followed by the new one).
pub fn generate_rotated(old_path: &Path, path: &Path) -> Result<(VerifyingKey, Rotation)> {
    let old = read_signing(old_path)?;
    let mut chain = read_rotations(&rotation_path(old_path))?;
    let rot_path = rotation_path(path);
    if rot_path.exists() {
        return Err(Error::param("FILE", rot_path.display(), "already exists; flat360 never overwrites a key"));
    }
    let new = generate(path)?;
    let cert = Rotation::sign(&old, &new);
    chain.push(cert.clone());
    let text: String = chain.iter().map(|c| format!("{}\n", c.line())).collect();
    std::fs::write(&rot_path, text).map_err(|e| Error::io(&rot_path, e))?;
    Ok((new, cert))
}

/// SHA-256 of the public key bytes, hex: the fingerprint written in every checkpoint.
pub fn fingerprint(key: &VerifyingKey) -> String {
    hex::encode(Sha256::digest(key.to_bytes()))
}

/// Signs a record hash.
pub fn sign(key: &SigningKey, msg: &[u8]) -> String {
    hex::encode(key.sign(msg).to_bytes())
}

/// Checks a hex signature of `msg`.
pub fn verify(key: &VerifyingKey, msg: &[u8], sig_hex: &str) -> bool {
    let Ok(bytes) = hex::decode(sig_hex) else { return false };
    let Ok(arr) = <[u8; 64]>::try_from(bytes.as_slice()) else { return false };
    key.verify(msg, &Signature::from_bytes(&arr)).is_ok()
}
