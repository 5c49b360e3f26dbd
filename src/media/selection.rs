//! Which frames of a recording the views want, decided once per frame in presentation order —
//! for every frame, decoded or not — so the decoder can leave undecoded what no view needs and
//! the frame numbering stays that of a full decode. Also what a packet says about itself
//! without decoding it: whether an H.264 picture is a reference for others, and which codecs
//! code every picture on its own.

use crate::config::Every;

/// The rules of a camera's views (one per view, in order), and the state `every_seconds`
/// needs: the last time bucket each view has seen.
#[derive(Debug, Clone)]
pub struct Selection {
    rules: Vec<Every>,
    /// A job-wide "every Nth frame" on top of each view's rule (`flatten --every`).
    every: u64,
    buckets: Vec<Option<i64>>,
}

impl Selection {
    /// The selection of views with `rules`, each also limited to every `every`th frame.
    pub fn new(rules: Vec<Every>, every: u64) -> Selection {
        let buckets = vec![None; rules.len()];
        Selection { rules, every: every.max(1), buckets }
    }

    /// The views' rules.
    pub fn rules(&self) -> &[Every] {
        &self.rules
    }

    /// True when some view wants every frame: nothing can be left undecoded.
    pub fn wants_all(&self) -> bool {
        self.every == 1 && self.rules.iter().any(Every::is_all)
    }

    /// True when every view wants only keyframes.
    pub fn keyframes_only(&self) -> bool {
        !self.rules.is_empty() && self.rules.iter().all(|r| *r == Every::Keyframes)
    }

    /// Which views want frame `index` (0-based, presentation order) at `time` seconds after
    /// the first frame; `key` when the container marks it a keyframe. Call once per frame, in
    /// order: `every_seconds` picks the first frame at or after each multiple of its period.
    pub fn choose(&mut self, index: u64, time: f64, key: bool) -> Vec<bool> {
        let nth = index.is_multiple_of(self.every);
        self.rules
            .iter()
            .zip(self.buckets.iter_mut())
            .map(|(rule, last)| {
                let wanted = match *rule {
                    Every::Frames(n) => index.is_multiple_of(n.max(1) as u64),
                    Every::Keyframes => key,
                    Every::Seconds(s) => {
                        // A small tolerance: 0.1 s at 30/1.001 fps is 2.997 frames of 1001/30000.
                        let b = (time / s + 1e-9).floor() as i64;
                        let new = last.is_none_or(|l| b > l);
                        if new {
                            *last = Some(b);
                        }
                        new
                    }
                };
                wanted && nth
            })
            .collect()
    }
}

/// Codecs that code every picture on its own (no picture refers to another): a picture no
/// view wants is never decoded.
pub fn intra_only(codec: ffmpeg_next::codec::Id) -> bool {
    use ffmpeg_next::codec::Id;
    matches!(
        codec,
        Id::MJPEG
            | Id::MJPEGB
            | Id::LJPEG
            | Id::JPEG2000
            | Id::PNG
            | Id::FFV1
            | Id::PRORES
            | Id::DNXHD
            | Id::RAWVIDEO
            | Id::HUFFYUV
            | Id::FFVHUFF
            | Id::UTVIDEO
    )
}

/// The NAL units of an H.264 or HEVC packet, in either framing: Annex B start codes (RTSP, MPEG-TS,
/// raw files) or 4-byte big-endian lengths (MP4, Matroska). None when it is neither.
fn nal_units(data: &[u8]) -> Option<Vec<&[u8]>> {
    // Length-prefixed: the lengths must walk exactly to the end.
    let mut units = Vec::new();
    let mut at = 0usize;
    while at + 4 <= data.len() {
        let n = u32::from_be_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]) as usize;
        let Some(end) = (at + 4).checked_add(n).filter(|&e| e <= data.len() && n > 0) else { break };
        units.push(&data[at + 4..end]);
        at = end;
    }
    if at == data.len() && !units.is_empty() {
        return Some(units);
    }
    // Annex B: a unit starts after each 00 00 01.
    let starts: Vec<usize> = data.windows(3).enumerate().filter(|(_, w)| *w == [0, 0, 1]).map(|(k, _)| k + 3).collect();
    if starts.first().is_none_or(|&s| data[..s - 3].iter().any(|&b| b != 0)) {
        return None;
    }
    let units = starts
        .iter()
        .enumerate()
        .map(|(k, &s)| {
            let end = starts.get(k + 1).map_or(data.len(), |&n| n - 3);
            let mut u = &data[s..end.max(s)];
            // Trailing zeros belong to the next start code (00 00 00 01).
            while let [rest @ .., 0] = u {
                u = rest;
            }
            u
        })
        .collect();
    Some(units)
}

/// True when an H.264 packet's picture is a reference for no other picture: every coded slice
/// (NAL types 1 and 5) has `nal_ref_idc` 0. False when unsure (no slice, framing unknown), so
/// a picture is only left undecoded when nothing can depend on it.
pub fn h264_disposable(data: &[u8]) -> bool {
    let Some(units) = nal_units(data) else { return false };
    let slices: Vec<u8> =
        units.iter().filter_map(|u| u.first().copied()).filter(|h| matches!(h & 0x1f, 1 | 5)).collect();
    !slices.is_empty() && slices.iter().all(|h| h & 0x60 == 0)
}

/// What an HEVC packet says without decoding it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HevcPacket {
    /// `sps_max_sub_layers_minus1` of a sequence parameter set it carries (the stream's highest
    /// temporal sub-layer).
    pub top_sub_layer: Option<u8>,
    /// The temporal sub-layer of its picture when every coded slice (VCL NAL types 0–31) is a
    /// sub-layer non-reference one (even types up to 14: TRAIL_N, TSA_N, STSA_N, RADL_N,
    /// RASL_N, RSV_VCL_N10/12/14) of that one sub-layer.
    pub non_reference_at: Option<u8>,
}

/// Reads an HEVC packet's NAL unit headers (two bytes: type in bits 1–6 of the first,
/// `nuh_temporal_id_plus1` in the low three of the second).
pub fn hevc_packet(data: &[u8]) -> HevcPacket {
    let Some(units) = nal_units(data) else { return HevcPacket::default() };
    hevc_units(&units)
}

fn hevc_units(units: &[&[u8]]) -> HevcPacket {
    let mut out = HevcPacket::default();
    let mut slices = 0usize;
    let mut non_ref: Option<Option<u8>> = None;
    for u in units {
        let [b0, b1, rest @ ..] = u else { continue };
        let kind = (b0 >> 1) & 0x3f;
        let tid = (b1 & 7).checked_sub(1);
        match kind {
            33 => {
                if let Some(first) = rest.first() {
                    out.top_sub_layer = Some((first >> 1) & 7);
                }
            }
            0..=31 => {
                slices += 1;
                let this = (kind <= 14 && kind % 2 == 0).then_some(tid).flatten();
                non_ref = Some(match non_ref {
                    None => this,
                    Some(prev) => prev.filter(|p| Some(*p) == this),
                });
            }
            _ => {}
        }
    }
    if slices > 0 {
        out.non_reference_at = non_ref.flatten();
    }
    out
}

/// The stream's highest temporal sub-layer from an HEVC decoder configuration (`hvcC`, as MP4
/// and Matroska carry it) or Annex B parameter sets (as some containers do); None when neither
/// holds a sequence parameter set.
pub fn hevc_top_sub_layer(extradata: &[u8]) -> Option<u8> {
    if extradata.len() > 23 && extradata[0] == 1 {
        // hvcC: a 23-byte header, then arrays of NAL units, each unit with a 2-byte length.
        let mut at = 23usize;
        for _ in 0..extradata[22] {
            let count = u16::from_be_bytes([*extradata.get(at + 1)?, *extradata.get(at + 2)?]);
            at += 3;
            for _ in 0..count {
                let n = u16::from_be_bytes([*extradata.get(at)?, *extradata.get(at + 1)?]) as usize;
                let unit = extradata.get(at + 2..at + 2 + n)?;
                if let Some(top) = hevc_units(&[unit]).top_sub_layer {
                    return Some(top);
                }
                at += 2 + n;
            }
        }
        return None;
    }
    hevc_packet(extradata).top_sub_layer
}

/// True when an HEVC picture is a reference for no other picture: a sub-layer non-reference
/// picture ([`HevcPacket::non_reference_at`]) of the stream's highest sub-layer `top` (one of a
/// lower sub-layer may still be referred to by pictures of higher ones). False when unsure.
pub fn hevc_disposable(packet: &HevcPacket, top: Option<u8>) -> bool {
    packet.non_reference_at.is_some() && packet.non_reference_at == top
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_seconds_picks_the_first_frame_of_each_period() {
        let mut s = Selection::new(vec![Every::Seconds(1.0), Every::Frames(3), Every::Keyframes], 1);
        let picked: Vec<Vec<bool>> = (0..8).map(|i| s.choose(i, i as f64 * 0.4, i == 5)).collect();
        // Times 0, .4, .8, 1.2, 1.6, 2.0, 2.4, 2.8: seconds picks 0, 3 and 5.
        let col = |k: usize| picked.iter().enumerate().filter(|(_, w)| w[k]).map(|(i, _)| i).collect::<Vec<_>>();
        assert_eq!(col(0), vec![0, 3, 5]);
        assert_eq!(col(1), vec![0, 3, 6]);
        assert_eq!(col(2), vec![5]);
        let mut j = Selection::new(vec![Every::Frames(1)], 2);
        assert!(!j.wants_all());
        assert_eq!((0..4).map(|i| j.choose(i, 0.0, false)[0]).collect::<Vec<_>>(), vec![true, false, true, false]);
        assert!(Selection::new(vec![Every::Frames(1), Every::Keyframes], 1).wants_all());
        assert!(Selection::new(vec![Every::Keyframes; 2], 1).keyframes_only());
    }

    #[test]
    fn disposable_h264_pictures_are_told_in_both_framings() {
        // A non-reference slice (nal_ref_idc 0, type 1) after an SEI; a reference slice (0x41).
        let nonref = [0x06u8, 0x05, 0x01, 0x80];
        let slice0 = [0x01u8, 0x9a, 0x22];
        let slice_ref = [0x41u8, 0x9a, 0x22];
        let avcc = |units: &[&[u8]]| -> Vec<u8> {
            units.iter().flat_map(|u| (u.len() as u32).to_be_bytes().into_iter().chain(u.iter().copied())).collect()
        };
        let annexb = |units: &[&[u8]]| -> Vec<u8> {
            units.iter().flat_map(|u| [0u8, 0, 0, 1].into_iter().chain(u.iter().copied())).collect()
        };
        assert!(h264_disposable(&avcc(&[&nonref, &slice0])));
        assert!(h264_disposable(&annexb(&[&nonref, &slice0])));
        assert!(!h264_disposable(&avcc(&[&nonref, &slice_ref])));
        assert!(!h264_disposable(&annexb(&[&slice0, &slice_ref])));
        assert!(!h264_disposable(&avcc(&[&nonref])), "no slice: unsure");
        assert!(!h264_disposable(&[0x12, 0x34, 0x56]), "neither framing");
        assert!(!h264_disposable(&[]));
    }

    #[test]
    fn hevc_non_reference_pictures_of_the_top_sub_layer_are_told() {
        let nal = |kind: u8, tid: u8, body: &[u8]| -> Vec<u8> {
            let mut u = vec![kind << 1, tid + 1];
            u.extend_from_slice(body);
            u
        };
        let annexb = |units: &[Vec<u8>]| -> Vec<u8> {
            units.iter().flat_map(|u| [0u8, 0, 0, 1].into_iter().chain(u.iter().copied())).collect()
        };
        let avcc = |units: &[Vec<u8>]| -> Vec<u8> {
            units.iter().flat_map(|u| (u.len() as u32).to_be_bytes().into_iter().chain(u.iter().copied())).collect()
        };
        let sei = nal(39, 0, &[0x05, 0x01]);
        // An SPS with sps_max_sub_layers_minus1 = 2 (bits 1–3 of its first byte: 0b0000_0100).
        let sps = nal(33, 0, &[0x04, 0x01]);
        for kind in [0u8, 2, 4, 6, 8, 10, 12, 14] {
            let p = hevc_packet(&avcc(&[sei.clone(), nal(kind, 2, &[0xaf])]));
            assert_eq!(p.non_reference_at, Some(2), "type {kind}");
            assert!(hevc_disposable(&p, Some(2)), "type {kind} on the top sub-layer");
            assert!(!hevc_disposable(&p, Some(3)), "type {kind} below the top: higher ones may refer to it");
            assert!(!hevc_disposable(&p, None), "type {kind}, the stream's sub-layers unknown");
        }
        for kind in [1u8, 3, 9, 16, 19, 21] {
            let p = hevc_packet(&annexb(&[nal(kind, 0, &[0xaf])]));
            assert_eq!(p.non_reference_at, None, "type {kind} is a reference (or an IRAP) picture");
            assert!(!hevc_disposable(&p, Some(0)));
        }
        // Slices of one picture that disagree, or no slice at all: unsure.
        assert_eq!(hevc_packet(&annexb(&[nal(0, 0, &[0xaf]), nal(1, 0, &[0xaf])])).non_reference_at, None);
        assert_eq!(hevc_packet(&annexb(&[nal(0, 0, &[0xaf]), nal(0, 1, &[0xaf])])).non_reference_at, None);
        assert_eq!(hevc_packet(&annexb(std::slice::from_ref(&sei))), HevcPacket::default());
        assert_eq!(hevc_packet(&[0x12, 0x34]), HevcPacket::default());
        // Parameter sets in band, in Annex B extradata and in an hvcC record.
        assert_eq!(hevc_packet(&annexb(&[sps.clone(), nal(19, 0, &[0xaf])])).top_sub_layer, Some(2));
        assert_eq!(hevc_top_sub_layer(&annexb(std::slice::from_ref(&sps))), Some(2));
        let mut hvcc = vec![1u8];
        hvcc.extend_from_slice(&[0; 21]);
        hvcc.push(2); // two arrays: a VPS (type 32), then the SPS
        let vps = nal(32, 0, &[0x0c, 0x01]);
        for unit in [&vps, &sps] {
            hvcc.extend_from_slice(&[unit[0] >> 1, 0, 1]);
            hvcc.extend_from_slice(&(unit.len() as u16).to_be_bytes());
            hvcc.extend_from_slice(unit);
        }
        assert_eq!(hevc_top_sub_layer(&hvcc), Some(2));
        assert_eq!(hevc_top_sub_layer(&hvcc[..hvcc.len() - 2]), None, "a truncated record is none");
        assert_eq!(hevc_top_sub_layer(&[]), None);
    }
}
