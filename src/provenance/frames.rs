//! The frames sidecar (docs/ledger.md "Frames"): the SHA-256 of every decoded frame of a
//! recording (or of a segment of one), committed by one `output` record whose `frames` member
//! holds an RFC 6962 Merkle root over them, instead of one ledger record per frame.
//!
//! Sidecar format (UTF-8 text, `\n` after every line): the header
//! `# flat360 frames 1: index pts sha256`, then one line per frame in decoding order:
//! `{index} {pts or -} {sha256}` (decimal index, decimal pts in the record's `time_base` or
//! `-`, 64 lower-case hex digits). A frame's hash is the SHA-256 of its Y, U and V planes,
//! each packed row after row without padding — what `ffmpeg -i … -f framehash -hash sha256
//! -pix_fmt yuv420p` prints for it. Merkle leaf i is `SHA-256(0x00 ‖ 32 raw bytes of frame
//! i's hash)`, interior nodes as for the ledger's checkpoints.
//!
//! Version 2 (header `# flat360 frames 2: index pts sha256 [packet]`) is written when some
//! frames were not decoded (no view wanted them, docs/ledger.md "Frames not decoded"): such a
//! frame's line ends with ` packet` and holds the SHA-256 of its compressed packet instead of
//! its pixels, and its leaf is `SHA-256(0x00 ‖ "packet" ‖ 32 raw bytes)`, so the tree commits
//! which frames were decoded and hashed and which were not.

use super::merkle::{leaf_hash, root, Hash};
use super::record::is_hex;
use serde_json::Value;

/// The sidecar's first line.
pub const SIDECAR_HEADER: &str = "# flat360 frames 1: index pts sha256";

/// The first line of a sidecar where some frames are committed by their packet.
pub const SIDECAR_HEADER_V2: &str = "# flat360 frames 2: index pts sha256 [packet]";

/// The marker of a frame committed by its packet, in its sidecar line and its leaf.
pub const PACKET: &str = "packet";

/// One line of a sidecar.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Line {
    /// The frame's index.
    pub index: u64,
    /// Its presentation timestamp.
    pub pts: Option<i64>,
    /// The SHA-256 (hex) of its pixels, or of its packet when `packet`.
    pub sha256: String,
    /// Not decoded: committed by its compressed packet.
    pub packet: bool,
}

/// The `tree` member of a frames record.
pub const TREE: &str = "rfc6962-sha256";

/// A decimal number as the writer writes it: digits, no sign, no leading zero.
fn plain_decimal(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) && (s == "0" || !s.starts_with('0'))
}

/// The lines of a sidecar after its header: (index, pts, sha256 hex) — of decoded frames'
/// pixels, or of packets where [`parse_lines`] says so. Every line, the header included, ends
/// with `\n`; numbers are plain decimal (a pts may have a `-` sign).
pub fn parse_sidecar(text: &str) -> std::result::Result<Vec<(u64, Option<i64>, String)>, String> {
    Ok(parse_lines(text)?.into_iter().map(|l| (l.index, l.pts, l.sha256)).collect())
}

/// The lines of a sidecar of either version after its header.
pub fn parse_lines(text: &str) -> std::result::Result<Vec<Line>, String> {
    let body = text.strip_suffix('\n').ok_or("the sidecar does not end with a newline")?;
    let mut lines = body.split('\n');
    let v2 = match lines.next() {
        Some(SIDECAR_HEADER) => false,
        Some(SIDECAR_HEADER_V2) => true,
        _ => return Err(format!("the first line is neither \"{SIDECAR_HEADER}\" nor \"{SIDECAR_HEADER_V2}\"")),
    };
    lines
        .enumerate()
        .map(|(k, l)| {
            let bad = || format!("line {}: expected \"index pts sha256\", got {l:?}", k + 2);
            let mut parts = l.split(' ');
            let (Some(i), Some(p), Some(h)) = (parts.next(), parts.next(), parts.next()) else {
                return Err(bad());
            };
            let packet = match (parts.next(), parts.next()) {
                (None, _) => false,
                (Some(PACKET), None) if v2 => true,
                _ => return Err(bad()),
            };
            if !plain_decimal(i) || !(p == "-" || plain_decimal(p.strip_prefix('-').unwrap_or(p))) {
                return Err(bad());
            }
            let index = i.parse::<u64>().map_err(|_| bad())?;
            let pts = if p == "-" { None } else { Some(p.parse::<i64>().map_err(|_| bad())?) };
            if !is_hex(h, 64) {
                return Err(bad());
            }
            Ok(Line { index, pts, sha256: h.to_string(), packet })
        })
        .collect()
}

/// The members of a frames record's `frames` object that its checks use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Summary {
    /// The recording as recorded (its path, or a stream's URL).
    pub input: String,
    /// The recording's SHA-256, when the record names it (`frames.input_sha256`).
    pub input_sha256: Option<String>,
    /// The first frame's index.
    pub first: u64,
    /// The last frame's index.
    pub last: u64,
    /// How many frames.
    pub count: u64,
    /// The Merkle root over them (hex).
    pub merkle_root: String,
}

impl Summary {
    /// True when every index from first to last is there (no frame was dropped): then a
    /// frame's place in the tree fixes its index.
    pub fn contiguous(&self) -> bool {
        self.last - self.first == self.count - 1
    }
}

/// True for an output record body that commits frames (it has a `frames` object).
pub fn is_frames_record(body: &Value) -> bool {
    body.get("frames").is_some_and(Value::is_object)
}

/// Reads and checks the `frames` object of an output record's body: whole numbers with
/// `1 ≤ count ≤ last − first + 1` (fewer when a live source's frames were dropped), a
/// 64-hex-digit root, the tree named [`TREE`].
pub fn summary(body: &Value) -> std::result::Result<Summary, String> {
    let f = body.get("frames").filter(|f| f.is_object()).ok_or("frames: not an object")?;
    let num = |k: &str| f.get(k).and_then(Value::as_u64).ok_or_else(|| format!("frames.{k}: not a whole number"));
    let (first, last, count) = (num("first")?, num("last")?, num("count")?);
    let merkle_root = f
        .get("merkle_root")
        .and_then(Value::as_str)
        .filter(|r| is_hex(r, 64))
        .ok_or("frames.merkle_root: not 64 lower-case hex digits")?
        .to_string();
    let tree = f.get("tree").and_then(Value::as_str).unwrap_or("");
    if tree != TREE {
        return Err(format!("frames.tree = {tree:?}: only {TREE:?} is known"));
    }
    if count == 0 || last < first || count - 1 > last - first {
        return Err(format!("frames: first = {first}, last = {last} and count = {count} do not agree"));
    }
    let input = f.get("input").and_then(Value::as_str).unwrap_or("").to_string();
    let input_sha256 = match f.get("input_sha256") {
        None => None,
        Some(v) => Some(
            v.as_str()
                .filter(|h| is_hex(h, 64))
                .ok_or("frames.input_sha256: not 64 lower-case hex digits")?
                .to_string(),
        ),
    };
    Ok(Summary { input, input_sha256, first, last, count, merkle_root })
}

/// The Merkle leaf of a frame's hash (hex): of its 32 raw bytes for a decoded frame, of
/// `packet` and the 32 raw bytes for a frame committed by its packet.
pub fn frame_leaf(sha256_hex: &str, packet: bool) -> Option<Hash> {
    let mut raw: Hash = [0; 32];
    hex::decode_to_slice(sha256_hex, &mut raw).ok()?;
    Some(match packet {
        false => leaf_hash(&raw),
        true => leaf_hash(&[PACKET.as_bytes(), &raw[..]].concat()),
    })
}

/// A sidecar that agrees with its record: the frames (index, sha256 hex, committed by its
/// packet) and their leaves.
pub type Checked = (Vec<(u64, String, bool)>, Vec<Hash>);

/// Checks a sidecar's text against its record's summary — as many lines as `count`, indices
/// increasing from `first` to `last` (one by one unless frames of a live source were
/// dropped), the Merkle root recomputed equal to `merkle_root` — and returns the frames
/// (index, sha256 hex) and their leaves. The error names the member at fault and both values.
pub fn check_sidecar(s: &Summary, text: &str) -> std::result::Result<Checked, String> {
    let lines = parse_lines(text)?;
    if lines.len() as u64 != s.count {
        return Err(format!("the sidecar holds {} frames, the record's count is {}", lines.len(), s.count));
    }
    let mut frames: Vec<(u64, String, bool)> = Vec::with_capacity(lines.len());
    let mut leaves = Vec::with_capacity(lines.len());
    for (k, Line { index, sha256: h, packet, .. }) in lines.into_iter().enumerate() {
        let line = k + 2;
        let after = frames.last().map(|(i, _, _)| *i);
        let wrong = match (k, after) {
            (0, _) if index != s.first => Some(format!("the record's first is {}", s.first)),
            (_, Some(prev)) if index <= prev => Some(format!("the line before has index {prev}")),
            _ if index > s.last => Some(format!("the record's last is {}", s.last)),
            _ => None,
        };
        if let Some(why) = wrong {
            return Err(format!(
                "line {line} of the sidecar has index {index}, {why} (indices increase from first to last, {}..={})",
                s.first, s.last
            ));
        }
        leaves.push(frame_leaf(&h, packet).ok_or_else(|| format!("line {line}: not a SHA-256"))?);
        frames.push((index, h, packet));
    }
    if let Some((i, _, _)) = frames.last().filter(|(i, _, _)| *i != s.last) {
        return Err(format!("the sidecar's last index is {i}, the record's last is {}", s.last));
    }
    let got = hex::encode(root(&leaves));
    if got != s.merkle_root {
        return Err(format!(
            "the Merkle root recomputed from the sidecar is {got}, the record's merkle_root is {}",
            s.merkle_root
        ));
    }
    Ok((frames, leaves))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn sidecars_parse_and_reject_damage() {
        let h = "ab".repeat(32);
        let text = format!("{SIDECAR_HEADER}\n0 512 {h}\n1 - {h}\n");
        assert_eq!(parse_sidecar(&text).unwrap(), vec![(0, Some(512), h.clone()), (1, None, h.clone())]);
        for bad in [
            format!("0 512 {h}\n"),
            format!("{SIDECAR_HEADER}\n0 512 {}\n", &h[..63]),
            format!("{SIDECAR_HEADER}\nx - {h}\n"),
            format!("{SIDECAR_HEADER}\n0 - {h} extra\n"),
            format!("{SIDECAR_HEADER}\n0 - {}\n", "AB".repeat(32)),
            format!("{SIDECAR_HEADER}\n0 - {h}"),
            format!("{SIDECAR_HEADER}\n0 - {h}\r\n"),
            format!("{SIDECAR_HEADER}\n01 - {h}\n"),
            format!("{SIDECAR_HEADER}\n+1 - {h}\n"),
            format!("{SIDECAR_HEADER}\n1 +5 {h}\n"),
        ] {
            assert!(parse_sidecar(&bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_sidecar_is_checked_against_its_summary() {
        let hs: Vec<String> = (0..5).map(|i| super::super::record::sha256_hex(&[i])).collect();
        let text = format!(
            "{SIDECAR_HEADER}\n{}",
            hs.iter().enumerate().map(|(i, h)| format!("{} - {h}\n", i + 3)).collect::<String>()
        );
        let leaves: Vec<Hash> = hs.iter().map(|h| frame_leaf(h, false).unwrap()).collect();
        let body = json!({ "frames": { "input": "x", "first": 3, "last": 7, "count": 5,
            "merkle_root": hex::encode(root(&leaves)), "tree": TREE } });
        let s = summary(&body).unwrap();
        assert_eq!(check_sidecar(&s, &text).unwrap().1, leaves);
        let mut wrong = s.clone();
        wrong.count = 4;
        assert!(check_sidecar(&wrong, &text).unwrap_err().contains("count"));
        let shifted = Summary { first: 2, ..s.clone() };
        assert!(check_sidecar(&shifted, &text).unwrap_err().contains("index"));
        let longer = Summary { last: 8, count: 5, ..s.clone() };
        assert!(check_sidecar(&longer, &text).unwrap_err().contains("last"));
        // A live source's dropped frames: indices with gaps, still increasing.
        let gaps = format!("{SIDECAR_HEADER}\n3 - {}\n5 - {}\n9 - {}\n", hs[0], hs[1], hs[2]);
        let three: Vec<Hash> = hs[..3].iter().map(|h| frame_leaf(h, false).unwrap()).collect();
        let g = Summary { first: 3, last: 9, count: 3, merkle_root: hex::encode(root(&three)), ..s.clone() };
        assert!(!g.contiguous() && s.contiguous());
        assert_eq!(check_sidecar(&g, &gaps).unwrap().0.len(), 3);
        let back = format!("{SIDECAR_HEADER}\n3 - {}\n5 - {}\n5 - {}\n", hs[0], hs[1], hs[2]);
        assert!(check_sidecar(&Summary { last: 5, ..g.clone() }, &back).unwrap_err().contains("index"));
        let other = Summary { merkle_root: "00".repeat(32), ..s };
        assert!(check_sidecar(&other, &text).unwrap_err().contains("merkle_root"));
        assert!(summary(&json!({ "frames": { "first": 3, "last": 7, "count": 4 } })).is_err());
    }

    #[test]
    fn frames_not_decoded_are_committed_as_packets() {
        let hs: Vec<String> = (0..3).map(|i| super::super::record::sha256_hex(&[i])).collect();
        let text = format!("{SIDECAR_HEADER_V2}\n0 0 {}\n1 512 {} packet\n2 1024 {} packet\n", hs[0], hs[1], hs[2]);
        let leaves: Vec<Hash> = hs.iter().enumerate().map(|(k, h)| frame_leaf(h, k > 0).unwrap()).collect();
        assert_ne!(leaves[1], frame_leaf(&hs[1], false).unwrap(), "the tree tells a packet from pixels");
        let s = Summary {
            input: "x".into(),
            input_sha256: None,
            first: 0,
            last: 2,
            count: 3,
            merkle_root: hex::encode(root(&leaves)),
        };
        let (frames, _) = check_sidecar(&s, &text).unwrap();
        assert_eq!(frames.iter().map(|f| f.2).collect::<Vec<_>>(), vec![false, true, true]);
        // The same hashes claimed as pixels do not meet the root; "packet" only in version 2.
        let as_pixels = format!("{SIDECAR_HEADER_V2}\n0 0 {}\n1 512 {}\n2 1024 {}\n", hs[0], hs[1], hs[2]);
        assert!(check_sidecar(&s, &as_pixels).unwrap_err().contains("merkle_root"));
        let v1 = text.replacen(SIDECAR_HEADER_V2, SIDECAR_HEADER, 1);
        assert!(parse_lines(&v1).is_err());
        assert!(parse_lines(&format!("{SIDECAR_HEADER_V2}\n0 0 {} pixels\n", hs[0])).is_err());
    }
}
