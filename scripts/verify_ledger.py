#!/usr/bin/env python3
"""Independent verifier of a flat360 provenance ledger, written from docs/ledger.md.

Uses only the Python standard library and the `cryptography` package (Ed25519). Checks every
line's canonical form, the hash chain, each record's SHA-256, every checkpoint's RFC 9162
Merkle tree head, Ed25519 signatures and key rotations under the trust model of
docs/ledger.md ("Trust"), and the SHA-256 of every input and output file a record names.
Exit status 0 when all holds; otherwise 1 with the first problem on stderr.

    verify_ledger.py LEDGER [--public-key FILE.pub]... [--trust FILE]... [--checkpoint FILE]
                            [--allow-open-tail] [--skip-files] [--root DIR]
    verify_ledger.py --check-proof PROOF [--public-key FILE.pub]... [--trust FILE]...

Paths (docs/ledger.md "Paths"): a relative path is relative to the ledger's folder; an
absolute one is looked up, with --root DIR, at the longest tail of it that names a file under
DIR, else where it was recorded; `<member>_bytes` (hex) holds a name that is not UTF-8. Each
frames record is checked against its sidecar (line count, indices first..=last, Merkle root).
A proof is a record's inclusion proof or a frame proof (docs/ledger.md "Frame proofs").

Without --public-key or --trust: integrity only (signatures are checked against the keys the
ledger announces itself, which proves nothing about who wrote it). With trusted keys: every
checkpoint must be signed by a trusted key or one a rotation from such a key introduced, and
every record covered by such a checkpoint.
"""
import argparse
import hashlib
import json
import math
import os
import re
import stat
import sys

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

GENESIS = "0" * 64
KINDS = {
    "start", "input", "frame", "output", "extract", "measure", "error", "recovery", "retired",
    "duplicate", "superseded", "processed", "failed", "interrupted", "connect", "gap", "disconnect", "reload",
    "config", "summary", "rotation", "checkpoint", "stop",
}
MEMBERS = {"seq", "time", "kind", "prev", "body", "hash", "sig"}
TIME = re.compile(r"[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9]{2}:[0-9]{2}:[0-9]{2}\.[0-9]{3}Z\Z", re.ASCII)
HEX64 = re.compile(r"[0-9a-f]{64}\Z", re.ASCII)
HEX128 = re.compile(r"[0-9a-f]{128}\Z", re.ASCII)
ROTATION_MEMBERS = ["new_key_fingerprint", "new_public_key", "old_key_fingerprint", "old_public_key", "signature"]


class Bad(Exception):
    pass


# --- canonical form (docs/ledger.md "Canonical form") ---------------------------------------

def enc_float(f):
    """A double as the ledger writes it: shortest round-trip digits; fixed notation when the
    decimal exponent of the first digit is in -5..15 (always with a fraction, `84.0`),
    otherwise `d[.ddd]e±X`."""
    if not math.isfinite(f):
        raise Bad("a number out of range")
    if f == 0:
        return "-0.0" if math.copysign(1.0, f) < 0 else "0.0"
    r = repr(f)
    sign = ""
    if r.startswith("-"):
        sign, r = "-", r[1:]
    mant, _, exp = r.partition("e")
    exp = int(exp) if exp else 0
    ip, _, fp = mant.partition(".")
    alld = ip + fp
    lead = len(alld) - len(alld.lstrip("0"))
    digits = alld.strip("0")
    e10 = exp + len(ip) - 1 - lead
    if -5 <= e10 <= 15:
        if e10 >= 0:
            return sign + digits[: e10 + 1].ljust(e10 + 1, "0") + "." + (digits[e10 + 1:] or "0")
        return sign + "0." + "0" * (-e10 - 1) + digits
    m = digits[0] + ("." + digits[1:] if len(digits) > 1 else "")
    return sign + m + "e" + ("+" if e10 > 0 else "-") + str(abs(e10))


ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\f": "\\f", "\n": "\\n", "\r": "\\r", "\t": "\\t"}


def enc_str(s):
    out = ['"']
    for ch in s:
        if ch in ESCAPES:
            out.append(ESCAPES[ch])
        elif ord(ch) < 0x20:
            out.append("\\u%04x" % ord(ch))
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def enc(v):
    if v is None:
        return "null"
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, int):
        if not -(2 ** 63) <= v < 2 ** 64:
            raise Bad("an integer beyond 64 bits")
        return str(v)
    if isinstance(v, float):
        return enc_float(v)
    if isinstance(v, str):
        return enc_str(v)
    if isinstance(v, list):
        return "[" + ",".join(enc(x) for x in v) + "]"
    if isinstance(v, dict):
        keys = sorted(v, key=lambda k: k.encode("utf-8"))
        return "{" + ",".join(enc_str(k) + ":" + enc(v[k]) for k in keys) + "}"
    raise Bad("unexpected value")


def reject_constant(c):
    raise Bad(f"{c} is not JSON")


def parse_line(raw):
    """A record from one line's bytes: (fields, canonical bytes). Raises Bad."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise Bad("not UTF-8")
    try:
        obj = json.loads(text, parse_constant=reject_constant)
    except Bad:
        raise
    except Exception as e:  # JSONDecodeError, RecursionError, ...
        raise Bad(f"not JSON: {e}")
    if not isinstance(obj, dict):
        raise Bad("not a JSON object")
    extra = set(obj) - MEMBERS
    if extra:
        raise Bad(f"unexpected member {sorted(extra)[0]!r}")
    for k in ("seq", "time", "kind", "prev", "body", "hash"):
        if k not in obj:
            raise Bad(f"member {k!r} missing")
    seq, time, kind, prev, body, h = (obj[k] for k in ("seq", "time", "kind", "prev", "body", "hash"))
    if not isinstance(seq, int) or isinstance(seq, bool) or not 0 <= seq < 2 ** 64:
        raise Bad("seq is not a whole number")
    if not isinstance(time, str) or not TIME.match(time):
        raise Bad("time is not YYYY-MM-DDTHH:MM:SS.mmmZ")
    if kind not in KINDS:
        raise Bad(f"unknown record kind {kind!r}")
    if not isinstance(prev, str) or not HEX64.match(prev):
        raise Bad("prev is not 64 lower-case hex digits")
    if not isinstance(body, dict):
        raise Bad("body is not an object")
    if not isinstance(h, str) or not HEX64.match(h):
        raise Bad("hash is not 64 lower-case hex digits")
    sig = obj.get("sig")
    if "sig" in obj and (not isinstance(sig, str) or not HEX128.match(sig)):
        raise Bad("sig is not 128 lower-case hex digits")
    try:
        prefix = '{"seq":%d,"time":%s,"kind":%s,"prev":"%s","body":%s' % (seq, enc_str(time), enc_str(kind), prev, enc(body))
        expected = prefix + ',"hash":"' + h + '"' + (',"sig":"' + sig + '"' if sig is not None else "") + "}"
        canonical = (prefix + "}").encode("utf-8")
    except UnicodeEncodeError:
        raise Bad("not in canonical form (a lone surrogate)")
    if expected != text:
        raise Bad("not in canonical form")
    return {"seq": seq, "time": time, "kind": kind, "prev": prev, "body": body, "hash": h, "sig": sig}, canonical


# --- Merkle trees (RFC 9162) ------------------------------------------------------------------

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


def verify_inclusion(index, size, leaf_hash, path, root):
    """RFC 9162 section 2.1.3.2."""
    if index >= size:
        return False
    fn, sn, r = index, size - 1, leaf_hash
    for p in path:
        if sn == 0:
            return False
        if fn & 1 or fn == sn:
            r = node(p, r)
            if not fn & 1:
                while not fn & 1 and fn != 0:
                    fn >>= 1
                    sn >>= 1
        else:
            r = node(r, p)
        fn >>= 1
        sn >>= 1
    return sn == 0 and r == root


# --- keys and trust ---------------------------------------------------------------------------

def public_key(hex_text):
    if not isinstance(hex_text, str) or not HEX64.match(hex_text):
        raise Bad("not an Ed25519 public key")
    try:
        return Ed25519PublicKey.from_public_bytes(bytes.fromhex(hex_text))
    except ValueError:
        raise Bad("not an Ed25519 public key")


def fingerprint_hex(hex_text):
    return hashlib.sha256(bytes.fromhex(hex_text)).hexdigest()


def signature_ok(key, sig_hex, msg):
    try:
        key.verify(bytes.fromhex(sig_hex), msg)
        return True
    except InvalidSignature:
        return False


def read_trusted(public_keys, trust_files):
    keys = {}
    for p in public_keys:
        with open(p) as f:
            h = f.read().strip()
        keys[fingerprint_hex(h)] = public_key(h)
    for p in trust_files:
        n = 0
        with open(p) as f:
            for i, line in enumerate(f, 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                h = line.split()[0]
                try:
                    keys[fingerprint_hex(h)] = public_key(h)
                except (Bad, ValueError):
                    print(f"verify_ledger: {p}: line {i}: not an Ed25519 public key", file=sys.stderr)
                    sys.exit(1)
                n += 1
        if n == 0:
            print(f"verify_ledger: {p}: the trust file lists no key", file=sys.stderr)
            sys.exit(1)
    return keys


def rotation(body):
    """(old fingerprint, old key, new fingerprint, new key) of a valid rotation body."""
    if sorted(body) != ROTATION_MEMBERS:
        raise Bad("key rotation: unexpected members")
    old_hex, new_hex = body["old_public_key"], body["new_public_key"]
    old, new = public_key(old_hex), public_key(new_hex)
    if body["old_key_fingerprint"] != fingerprint_hex(old_hex) or body["new_key_fingerprint"] != fingerprint_hex(new_hex):
        raise Bad("key rotation: a key fingerprint does not match its public key")
    sig = body["signature"]
    if not isinstance(sig, str) or not HEX128.match(sig):
        raise Bad("key rotation: signature is not 128 lower-case hex digits")
    msg = f"flat360-key-rotation-v1:{old_hex}:{new_hex}".encode("ascii")
    if not signature_ok(old, sig, msg):
        raise Bad("the key rotation's signature does not verify with the old key")
    return fingerprint_hex(old_hex), old, fingerprint_hex(new_hex), new


def checkpoint_body(body):
    if sorted(body) != ["key_fingerprint", "root", "tree_size"]:
        raise Bad("checkpoint body must hold key_fingerprint, root and tree_size")
    size, root, fp = body["tree_size"], body["root"], body["key_fingerprint"]
    if not isinstance(size, int) or isinstance(size, bool) or size < 0:
        raise Bad("checkpoint tree_size is not a whole number")
    if not isinstance(root, str) or not HEX64.match(root):
        raise Bad("checkpoint root is not 64 hex digits")
    if fp is not None and (not isinstance(fp, str) or not HEX64.match(fp)):
        raise Bad("checkpoint key_fingerprint is neither 64 hex digits nor null")
    return size, root, fp


def clean(last_two):
    return last_two[1] == "stop" or last_two == ("stop", "checkpoint")


# --- paths (docs/ledger.md "Paths") ------------------------------------------------------------

def recorded_path(body, key):
    """The path `key` of a body as bytes: `key_bytes` (hex) when present, else the text."""
    hx = body.get(key + "_bytes")
    if isinstance(hx, str):
        try:
            return bytes.fromhex(hx)
        except ValueError:
            return None
    p = body.get(key)
    return os.fsencode(p) if isinstance(p, str) else None


def resolve(recorded, base, root):
    """Where a recorded path is now: a relative one in the ledger's folder `base`; an
    absolute one at the longest tail of it naming a file under `root`, else as recorded."""
    if not recorded.startswith(b"/"):
        return os.path.join(base, recorded)
    if root is not None:
        parts = [c for c in recorded.split(b"/") if c and c != b"."]
        for k in range(len(parts)):
            candidate = os.path.join(root, *parts[k:])
            if os.path.isfile(candidate):
                return candidate
    return recorded


def show(p):
    return os.fsdecode(p)


# --- frames sidecars (docs/ledger.md "Frames") -------------------------------------------------

SIDECAR_HEADER = "# flat360 frames 1: index pts sha256"
# Version 2: a frame not decoded ends its line with " packet" and holds its packet's SHA-256.
SIDECAR_HEADER_V2 = "# flat360 frames 2: index pts sha256 [packet]"
SIDECAR_LINE = re.compile(r"(0|[1-9][0-9]*) (-|-?(?:0|[1-9][0-9]*)) ([0-9a-f]{64})( packet)?\Z", re.ASCII)


def frames_summary(body):
    f = body.get("frames")
    if not isinstance(f, dict):
        raise Bad("frames: not an object")
    out = {}
    for k in ("first", "last", "count"):
        v = f.get(k)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise Bad(f"frames.{k}: not a whole number")
        out[k] = v
    root = f.get("merkle_root")
    if not isinstance(root, str) or not HEX64.match(root):
        raise Bad("frames.merkle_root: not 64 lower-case hex digits")
    if f.get("tree") != "rfc6962-sha256":
        raise Bad("frames.tree: only rfc6962-sha256 is known")
    if out["count"] == 0 or out["last"] < out["first"] or out["count"] - 1 > out["last"] - out["first"]:
        raise Bad("frames: first, last and count do not agree")
    out["merkle_root"] = root
    out["input"] = f.get("input") if isinstance(f.get("input"), str) else ""
    sha = f.get("input_sha256")
    if sha is not None and not (isinstance(sha, str) and HEX64.match(sha)):
        raise Bad("frames.input_sha256: not 64 lower-case hex digits")
    out["input_sha256"] = sha
    return out


def frame_leaf(sha_hex, packet=False):
    """A decoded frame's leaf is over its pixel hash; a frame not decoded's over b"packet" + its packet hash."""
    return leaf((b"packet" if packet else b"") + bytes.fromhex(sha_hex))


def check_sidecar(s, content):
    """The frames' leaves; raises Bad naming the member at fault."""
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError:
        raise Bad("the sidecar is not UTF-8")
    if not text.endswith("\n"):
        raise Bad("the sidecar does not end with a newline")
    lines = text[:-1].split("\n")
    if lines[0] not in (SIDECAR_HEADER, SIDECAR_HEADER_V2):
        raise Bad(f"the sidecar's first line is neither {SIDECAR_HEADER!r} nor {SIDECAR_HEADER_V2!r}")
    v2 = lines[0] == SIDECAR_HEADER_V2
    lines = lines[1:]
    if len(lines) != s["count"]:
        raise Bad(f"the sidecar holds {len(lines)} frames, the record's count is {s['count']}")
    leaves, prev = [], None
    for k, line in enumerate(lines):
        m = SIDECAR_LINE.match(line)
        if not m or (m.group(4) and not v2) or int(m.group(1)) >= 2 ** 64 or (m.group(2) != "-" and not -(2 ** 63) <= int(m.group(2)) < 2 ** 63):
            raise Bad(f"line {k + 2} of the sidecar is not \"index pts sha256\"")
        index = int(m.group(1))
        # Increasing from first to last; one by one unless a live source's frames were dropped.
        if (k == 0 and index != s["first"]) or (prev is not None and index <= prev) or index > s["last"]:
            raise Bad(f"line {k + 2} of the sidecar has index {index}: indices must increase from first to last")
        prev = index
        leaves.append(frame_leaf(m.group(3), bool(m.group(4))))
    if prev != s["last"]:
        raise Bad(f"the sidecar's last index is {prev}, the record's last is {s['last']}")
    if mth(leaves).hex() != s["merkle_root"]:
        raise Bad("the Merkle root recomputed from the sidecar differs from the record's merkle_root")
    return leaves


# --- the ledger -------------------------------------------------------------------------------

def fail(seq, why):
    print(f"verify_ledger: record {seq}: {why}", file=sys.stderr)
    sys.exit(1)


def verify(args):
    trusted = read_trusted(args.public_key, args.trust)
    trusted_mode = bool(trusted)
    known = dict(trusted)  # fingerprint -> key: trusted and rotated-in, or announced
    data = open(args.ledger, "rb").read()
    lines = data.split(b"\n")
    if lines[-1]:
        fail(len(lines) - 1, "torn last line")
    lines = lines[:-1]
    if not lines:
        fail(0, "the ledger holds no record (every ledger begins with a start record)")
    prev, leaves, records = GENESIS, [], []
    superseded = []  # (record, path, abs_path, SHA-256 before) of watched files replaced
    checkpoints = signatures = rotations = 0
    covered, last_two, claims, signers = 0, (None, None), [], []
    for seq, raw in enumerate(lines):
        try:
            rec, canonical = parse_line(raw)
        except Bad as e:
            fail(seq, str(e))
        if rec["seq"] != seq:
            fail(seq, f"sequence number {rec['seq']}")
        if rec["prev"] != prev:
            fail(seq, "chain broken")
        if hashlib.sha256(canonical).hexdigest() != rec["hash"]:
            fail(seq, "hash does not match the record's content")
        kind, body, sig = rec["kind"], rec["body"], rec["sig"]
        if sig is not None and kind != "checkpoint":
            fail(seq, "only checkpoints are signed")
        try:
            if kind == "checkpoint":
                size, root, fp = checkpoint_body(body)
                if size != len(leaves) or root != mth(leaves).hex():
                    raise Bad("checkpoint tree head does not match")
                if (fp is None) != (sig is None):
                    raise Bad("key fingerprint and signature must come together")
                if fp is None and trusted_mode:
                    raise Bad("checkpoint is not signed")
                if fp is not None:
                    if fp not in known:
                        raise Bad(f"checkpoint signed by key {fp}, which is not "
                                  + ("trusted" if trusted_mode else "announced by the ledger"))
                    if not signature_ok(known[fp], sig, bytes.fromhex(rec["hash"])):
                        raise Bad("wrong signature")
                    signatures += 1
                    covered = seq + 1
                    if fp not in signers:
                        signers.append(fp)
                checkpoints += 1
            elif kind == "rotation":
                old_fp, old, new_fp, new = rotation(body)
                if trusted_mode and old_fp not in known:
                    raise Bad(f"key rotation endorsed by key {old_fp}, which is not trusted")
                if not trusted_mode:
                    known[old_fp] = old
                known[new_fp] = new
                rotations += 1
            elif kind == "start":
                pk = body.get("public_key")
                if pk is not None:
                    k = public_key(pk)
                    if body.get("key_fingerprint") != fingerprint_hex(pk):
                        raise Bad("start key_fingerprint does not match its public_key")
                    if not trusted_mode:
                        known[fingerprint_hex(pk)] = k
            elif kind == "recovery":
                t = body.get("truncated_bytes")
                truncated = t if isinstance(t, int) and not isinstance(t, bool) and t >= 0 else 0
                if clean(last_two) and truncated == 0:
                    raise Bad("a recovery record after a clean stop")
                lost = body.get("lost_outputs")
                claims += [(seq, p) for p in (lost if isinstance(lost, list) else []) if isinstance(p, str)]
            elif kind == "retired":
                paths = body.get("paths")
                claims += [(seq, p) for p in (paths if isinstance(paths, list) else []) if isinstance(p, str)]
            elif kind == "superseded":
                before = body.get("previous_sha256")
                if not isinstance(before, str) or not HEX64.match(before):
                    raise Bad("a superseded record without the previous_sha256 it replaces")
                superseded.append((seq, recorded_path(body, "path"), recorded_path(body, "abs_path"), before))
        except Bad as e:
            fail(seq, str(e))
        records.append(rec)
        leaves.append(leaf(canonical))
        prev = rec["hash"]
        last_two = (last_two[1], kind)
    n = len(records)

    if args.checkpoint:
        raw = open(args.checkpoint, "rb").read()
        if raw.endswith(b"\n"):
            raw = raw[:-1]
        try:
            kept, kept_canonical = parse_line(raw)
            if kept["kind"] != "checkpoint":
                raise Bad("not a checkpoint")
            if hashlib.sha256(kept_canonical).hexdigest() != kept["hash"]:
                raise Bad("hash does not match its content")
            _, _, fp = checkpoint_body(kept["body"])
        except Bad as e:
            print(f"verify_ledger: {args.checkpoint}: kept checkpoint: {e}", file=sys.stderr)
            sys.exit(1)
        if kept["seq"] >= n:
            print(f"verify_ledger: truncated: the kept checkpoint is record {kept['seq']}, the ledger ends after {n}",
                  file=sys.stderr)
            sys.exit(1)
        if records[kept["seq"]]["hash"] != kept["hash"]:
            fail(kept["seq"], "differs from the kept checkpoint")
        if fp is not None and kept["sig"] is not None:
            if fp not in known or not signature_ok(known[fp], kept["sig"], bytes.fromhex(kept["hash"])):
                print(f"verify_ledger: {args.checkpoint}: kept checkpoint: not signed by a trusted key", file=sys.stderr)
                sys.exit(1)
        elif trusted_mode:
            print(f"verify_ledger: {args.checkpoint}: kept checkpoint: not signed", file=sys.stderr)
            sys.exit(1)

    if trusted_mode and covered < n and not args.allow_open_tail:
        fail(covered, f"not covered by a checkpoint signed by a trusted key ({n - covered} after the last one)")

    def excused(rec, path):
        abs_path = rec["body"].get("abs_path")
        return any(c > rec["seq"] and (p == path or p == abs_path) and (not trusted_mode or c < covered)
                   for c, p in claims)

    def superseded_by(rec):
        """A later superseded record saying the file of input `rec` was replaced (covered by a
        trusted checkpoint in trusted mode)."""
        body = rec["body"]
        p, a = recorded_path(body, "path"), recorded_path(body, "abs_path")
        names = {x for x in (p, a) if x is not None}
        return any(c > rec["seq"] and before == body.get("sha256") and names & {q, qa}
                   and (not trusted_mode or c < covered) for c, q, qa, before in superseded)

    def read_recorded(path, size):
        """A regular file's bytes, at most one past its recorded size (a device named by a
        hostile ledger is never read)."""
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(0, "not a regular file; only regular files are read")
        limit = size + 1 if isinstance(size, int) and size >= 0 else st.st_size + 1
        with open(path, "rb") as f:
            return f.read(limit)

    base = os.fsencode(os.path.dirname(os.path.abspath(args.ledger)))
    root = os.fsencode(args.root) if args.root else None
    checked = frames_checked = 0
    if not args.skip_files:
        for rec in records:
            body = rec["body"]
            if rec["kind"] not in ("input", "output"):
                continue
            recorded, digest = recorded_path(body, "path"), body.get("sha256")
            if recorded is None or not isinstance(digest, str):
                continue
            if rec["kind"] == "output" and excused(rec, body.get("path")):
                continue
            found = resolve(recorded, base, root)
            replaced = rec["kind"] == "input" and superseded_by(rec)
            try:
                content = read_recorded(found, body.get("size"))
            except OSError as e:
                if replaced:
                    continue
                hint = ""
                if recorded.startswith(b"/"):
                    hint = (f"; not found under --root {args.root} either" if root is not None
                            else "; recorded outside the ledger's folder: if it was moved, give --root DIR")
                fail(rec["seq"], f"{rec['kind']} {show(found)}: {e.strerror}{hint}")
            if hashlib.sha256(content).hexdigest() != digest or body.get("size") != len(content):
                if replaced:
                    continue
                fail(rec["seq"], f"{rec['kind']} {show(found)}: SHA-256 does not match")
            checked += 1
            if rec["kind"] == "output" and isinstance(body.get("frames"), dict):
                try:
                    check_sidecar(frames_summary(body), content)
                except Bad as e:
                    fail(rec["seq"], f"frames sidecar {show(found)}: {e}")
                frames_checked += 1
    print(f"ok: {n} records, {checkpoints} checkpoints, {signatures} signatures, {rotations} key rotations, "
          f"{checked} files, {frames_checked} frames records")
    keys = ", ".join(signers) or "none"
    if not trusted_mode:
        print(f"integrity only: no trusted key given; authenticity not checked (keys the ledger announces: {keys})")
    elif covered == n:
        print(f"authentic: all {n} records are covered by checkpoints signed by trusted keys ({keys})")
    else:
        print(f"authentic up to record {covered - 1}: open tail: {n - covered} records after the last signed "
              f"checkpoint not covered (--allow-open-tail)")


# --- inclusion proofs -------------------------------------------------------------------------

def check_proof(args):
    trusted = read_trusted(args.public_key, args.trust)

    def bad(why):
        print(f"verify_ledger: {args.check_proof}: {why}", file=sys.stderr)
        sys.exit(1)

    try:
        proof = json.load(open(args.check_proof))
    except Exception as e:
        bad(f"not JSON: {e}")
    if isinstance(proof, dict) and proof.get("format") == "flat360-frame-proof-v1":
        check_frame_proof(proof, trusted, bad)
        return
    rec, size, fp = check_record_proof(proof, trusted, bad, "")
    if trusted:
        print(f"ok: record {rec['seq']} is included in the tree of {size} records; signed by trusted key {fp}")
    else:
        print(f"ok: record {rec['seq']} is included in the tree of {size} records; integrity only")


def check_record_proof(proof, trusted, bad, where):
    """Checks a flat360-inclusion-proof-v1 document; returns (record, tree size, signer)."""
    def line(text, what):
        if not isinstance(text, str):
            bad(f"{where}{what} missing")
        try:
            rec, canonical = parse_line(text.encode("utf-8"))
        except (Bad, UnicodeEncodeError) as e:
            bad(f"{where}{what}: {e}")
        if hashlib.sha256(canonical).hexdigest() != rec["hash"]:
            bad(f"{where}{what}: its hash does not match its content")
        return rec, canonical

    if not isinstance(proof, dict) or proof.get("format") != "flat360-inclusion-proof-v1":
        bad(f"{where}not a flat360-inclusion-proof-v1 document")
    rec, canonical = line(proof.get("record"), "record")
    cp, _ = line(proof.get("checkpoint"), "checkpoint")
    if cp["kind"] != "checkpoint":
        bad(f"{where}checkpoint: not a checkpoint record")
    try:
        size, root, fp = checkpoint_body(cp["body"])
    except Bad as e:
        bad(f"{where}{e}")
    if size != cp["seq"] or proof.get("tree_size") != size or proof.get("root") != root:
        bad(f"{where}tree_size or root differ from the checkpoint's")
    if proof.get("leaf_index") != rec["seq"]:
        bad(f"{where}leaf_index does not match the record's sequence number")
    path = proof.get("audit_path")
    if not isinstance(path, list) or not all(isinstance(h, str) and HEX64.match(h) for h in path):
        bad(f"{where}audit_path must be a list of 64 hex digits")
    if not verify_inclusion(rec["seq"], size, leaf(canonical), [bytes.fromhex(h) for h in path], bytes.fromhex(root)):
        bad(f"{where}the record is not included in the checkpoint's tree")
    if trusted:
        known = dict(trusted)
        rots = proof.get("rotations", [])
        if not isinstance(rots, list):
            bad(f"{where}rotations is not a list")
        for i, text in enumerate(rots):
            r, _ = line(text, f"rotation {i}")
            if r["kind"] != "rotation" or r["seq"] >= cp["seq"]:
                bad(f"{where}rotation {i}: not a rotation record before the checkpoint")
            try:
                old_fp, _, new_fp, new = rotation(r["body"])
            except Bad as e:
                bad(f"{where}rotation {i}: {e}")
            if old_fp in known:
                known[new_fp] = new
        if cp["sig"] is None or fp is None:
            bad(f"{where}the checkpoint is not signed")
        if fp not in known:
            bad(f"{where}the checkpoint is signed by key {fp}, which is not trusted")
        if not signature_ok(known[fp], cp["sig"], bytes.fromhex(cp["hash"])):
            bad(f"{where}the checkpoint's signature does not verify")
    return rec, size, fp


def same_tail(a, b):
    a = [c for c in a.split("/") if c and c not in (".", "..")]
    b = [c for c in b.split("/") if c and c not in (".", "..")]
    n = min(len(a), len(b))
    return n > 0 and a[-n:] == b[-n:]


def names_recording(body, frames_input):
    """True when the frames record's `input` names input record `body` (docs/ledger.md)."""
    if not frames_input:
        return False
    if frames_input in (body.get("path"), body.get("abs_path"), body.get("url")):
        return True
    p = recorded_path(body, "path")
    return p is not None and same_tail(os.fsdecode(p), frames_input)


def check_frame_proof(proof, trusted, bad):
    """docs/ledger.md "Frame proofs": both record proofs, then the frame in the record's root."""
    frec, size, fp = check_record_proof(proof.get("frames_record"), trusted, bad, "frames_record: ")
    irec, _, _ = check_record_proof(proof.get("input_record"), trusted, bad, "input_record: ")
    if proof["frames_record"].get("checkpoint") != proof["input_record"].get("checkpoint"):
        bad("the frames record and the input record are proven against different checkpoints: both must be in one "
            "tree")
    if frec["kind"] != "output" or not isinstance(frec["body"].get("frames"), dict):
        bad(f"frames_record: record {frec['seq']} is not a frames record")
    try:
        s = frames_summary(frec["body"])
    except Bad as e:
        bad(f"frames_record: {e}")
    if irec["kind"] != "input" or irec["seq"] >= frec["seq"] or not names_recording(irec["body"], s["input"]):
        bad(f"input_record: record {irec['seq']} is not an earlier input record of the recording that record "
            f"{frec['seq']} commits")
    if s["input_sha256"] is not None and irec["body"].get("sha256") != s["input_sha256"]:
        bad(f"input_record: record {irec['seq']} has another SHA-256 than the recording record {frec['seq']} "
            "commits frames of")
    frame = proof.get("frame")
    if not isinstance(frame, dict):
        bad("frame missing")
    index, sha = frame.get("index"), frame.get("sha256")
    if not isinstance(index, int) or isinstance(index, bool) or index < 0:
        bad("frame.index is not a whole number")
    if not isinstance(sha, str) or not HEX64.match(sha):
        bad("frame.sha256 is not 64 lower-case hex digits")
    hashed = frame.get("hashed")
    if hashed not in (None, "packet"):
        bad(f"frame.hashed = {hashed!r}: only \"packet\" is known")
    packet = hashed == "packet"
    if not s["first"] <= index <= s["last"]:
        bad(f"frame.index {index} is outside the record's frames {s['first']}..={s['last']}")
    leaf_index = proof.get("leaf_index")
    if not isinstance(leaf_index, int) or isinstance(leaf_index, bool) or not 0 <= leaf_index < s["count"]:
        bad("leaf_index is not a place in the frames record's tree")
    contiguous = s["last"] - s["first"] == s["count"] - 1
    if contiguous and leaf_index != index - s["first"]:
        bad("leaf_index is not frame.index - first")
    if leaf_index > index - s["first"] or s["count"] - 1 - leaf_index > s["last"] - index:
        bad(f"leaf_index {leaf_index} cannot hold frame {index}")
    if proof.get("frame_count") != s["count"] or proof.get("merkle_root") != s["merkle_root"]:
        bad("frame_count or merkle_root differ from the frames record's")
    path = proof.get("audit_path")
    if not isinstance(path, list) or not all(isinstance(h, str) and HEX64.match(h) for h in path):
        bad("audit_path must be a list of 64 hex digits")
    if not verify_inclusion(leaf_index, s["count"], frame_leaf(sha, packet), [bytes.fromhex(h) for h in path],
                            bytes.fromhex(s["merkle_root"])):
        bad("the frame's hash is not included in the frames record's Merkle root")
    recording = irec["body"].get("path") or irec["body"].get("url")
    signed = f"signed by trusted key {fp}" if trusted else "integrity only"
    what = "not been decoded (no view wanted it); its compressed packet has " if packet else ""
    print(f"ok: frame {index} of {recording} (SHA-256 {irec['body'].get('sha256')}) has {what}SHA-256 {sha}; "
          f"records {irec['seq']} and {frec['seq']} are included in the tree of {size} records; {signed}")
    if not contiguous:
        print("note: frames of this live recording were dropped: the tree fixes the frame's place among the committed "
              "frames, not its index (the sidecar gives the index)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("ledger", nargs="?")
    ap.add_argument("--public-key", action="append", default=[])
    ap.add_argument("--trust", action="append", default=[])
    ap.add_argument("--checkpoint")
    ap.add_argument("--allow-open-tail", action="store_true")
    ap.add_argument("--skip-files", action="store_true")
    ap.add_argument("--root")
    ap.add_argument("--check-proof", metavar="PROOF")
    args = ap.parse_args()
    if args.check_proof:
        check_proof(args)
    elif args.ledger:
        verify(args)
    else:
        ap.error("a LEDGER or --check-proof PROOF is needed")


if __name__ == "__main__":
    main()
