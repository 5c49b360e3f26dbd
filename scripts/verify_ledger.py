#!/usr/bin/env python3
"""Independent verifier of a flat360 provenance ledger (docs/ledger.md).

Uses only the Python standard library and the `cryptography` package (Ed25519). Checks every
line's format, the hash chain, each record's SHA-256, every checkpoint's RFC 9162 Merkle tree
head, Ed25519 signatures (with --public-key, or the key the ledger's start record announces),
and the SHA-256 of every input and output file a record names. Exit status 0 when all holds;
otherwise 1 with the first problem on stderr.

    verify_ledger.py LEDGER [--public-key FILE.pub] [--skip-files]
"""
import argparse
import hashlib
import json
import re
import sys

GENESIS = "0" * 64
TAIL = re.compile(r',"hash":"([0-9a-f]{64})"(?:,"sig":"([0-9a-f]{128})")?\}$')


def leaf(data):
    return hashlib.sha256(b"\x00" + data).digest()


def node(left, right):
    return hashlib.sha256(b"\x01" + left + right).digest()


def mth(leaves):
    """Merkle tree head, RFC 9162 section 2.1.1."""
    n = len(leaves)
    if n == 0:
        return hashlib.sha256(b"").digest()
    if n == 1:
        return leaves[0]
    k = 1
    while k * 2 < n:
        k *= 2
    return node(mth(leaves[:k]), mth(leaves[k:]))


def fail(seq, why):
    print(f"verify_ledger: record {seq}: {why}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ledger")
    ap.add_argument("--public-key")
    ap.add_argument("--skip-files", action="store_true")
    args = ap.parse_args()

    key = None
    if args.public_key:
        from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

        with open(args.public_key) as f:
            key = Ed25519PublicKey.from_public_bytes(bytes.fromhex(f.read().strip()))

    data = open(args.ledger, "rb").read()
    if data and not data.endswith(b"\n"):
        fail(data.count(b"\n"), "torn last line")
    lines = data.split(b"\n")[:-1] if data else []
    prev, leaves, files, signatures, checkpoints = GENESIS, [], [], 0, 0
    for seq, raw in enumerate(lines):
        text = raw.decode("utf-8")
        m = TAIL.search(text)
        if not m:
            fail(seq, "no trailing hash member")
        canonical = (text[: m.start()] + "}").encode("utf-8")
        if hashlib.sha256(canonical).hexdigest() != m.group(1):
            fail(seq, "hash does not match the record's content")
        rec = json.loads(canonical)
        if list(rec.keys()) != ["seq", "time", "kind", "prev", "body"]:
            fail(seq, "unexpected members")
        if rec["seq"] != seq:
            fail(seq, f"sequence number {rec['seq']}")
        if rec["prev"] != prev:
            fail(seq, "chain broken")
        body = rec["body"]
        if rec["kind"] == "start" and key is None and body.get("public_key"):
            from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

            key = Ed25519PublicKey.from_public_bytes(bytes.fromhex(body["public_key"]))
        if rec["kind"] == "checkpoint":
            if body["tree_size"] != len(leaves) or body["root"] != mth(leaves).hex():
                fail(seq, "checkpoint tree head does not match")
            if body.get("key_fingerprint") and not m.group(2):
                fail(seq, "checkpoint not signed")
            checkpoints += 1
        if m.group(2):
            if key is None:
                fail(seq, "signed but no public key")
            from cryptography.exceptions import InvalidSignature
            from cryptography.hazmat.primitives import serialization

            raw_key = key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
            fp = hashlib.sha256(raw_key).hexdigest()
            if body.get("key_fingerprint") not in (None, fp):
                fail(seq, "signed by another key")
            try:
                key.verify(bytes.fromhex(m.group(2)), bytes.fromhex(m.group(1)))
            except InvalidSignature:
                fail(seq, "wrong signature")
            signatures += 1
        if rec["kind"] in ("input", "output") and "path" in body:
            files.append((seq, rec["kind"], body["path"], body["sha256"]))
        leaves.append(leaf(canonical))
        prev = m.group(1)
    lost = set()
    for raw in lines:
        rec = json.loads(TAIL.sub("}", raw.decode("utf-8")))
        if rec["kind"] == "recovery":
            lost.update(rec["body"].get("lost_outputs", []))
        if rec["kind"] == "retired":
            lost.update(rec["body"].get("paths", []))
    checked = 0
    if not args.skip_files:
        for seq, kind, path, digest in files:
            if kind == "output" and path in lost:
                continue
            try:
                with open(path, "rb") as f:
                    if hashlib.sha256(f.read()).hexdigest() != digest:
                        fail(seq, f"{kind} {path}: SHA-256 does not match")
            except OSError as e:
                fail(seq, f"{kind} {path}: {e}")
            checked += 1
    print(f"ok: {len(lines)} records, {checkpoints} checkpoints, {signatures} signatures, {checked} files")


if __name__ == "__main__":
    main()
