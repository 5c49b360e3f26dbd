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

/// The NAL units of an H.264 packet, in either framing: Annex B start codes (RTSP, MPEG-TS,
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
}
