//! Ed25519 signing keys as small text files: the secret seed (64 hex digits, mode 0600) in
//! FILE and the public key (64 hex digits) in FILE.pub.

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
    getrandom::getrandom(&mut seed).map_err(|e| Error::Unsupported(format!("no randomness: {e}")))?;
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

/// Reads a secret key written by [`generate`].
pub fn read_signing(path: &Path) -> Result<SigningKey> {
    Ok(SigningKey::from_bytes(&read_hex32(path, "signing key")?))
}

/// Reads a public key (FILE.pub).
pub fn read_verifying(path: &Path) -> Result<VerifyingKey> {
    VerifyingKey::from_bytes(&read_hex32(path, "public key")?)
        .map_err(|_| Error::decode(path.to_path_buf(), "not a valid Ed25519 public key"))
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
