//! The table format: what one output pixel of a remap table says — where its first tap lies
//! in which pyramid level, with which sub-pixel phases, and whether it needs bounds handling,
//! the background or a blend of two samples.
//!
//! Plain data at the bottom of `remap/`: this file imports nothing of the crate, and never
//! computes a position, reads a source, packs a table or picks an instruction set.

/// What an entry's output pixel needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Every tap inside the source: read without bounds handling.
    Interior = 0,
    /// Some tap outside: wrap (360° panoramas) or clamp each tap.
    Edge = 1,
    /// Outside the lens or the frame: the background colour.
    Background = 2,
    /// Two samples mixed; the second and the weight are in the blend table.
    Blend = 3,
}

impl Kind {
    /// The kind whose `u8` value is `k`, if any.
    pub(crate) fn from_u8(k: u8) -> Option<Kind> {
        Some(match k {
            0 => Kind::Interior,
            1 => Kind::Edge,
            2 => Kind::Background,
            3 => Kind::Blend,
            _ => return None,
        })
    }
}

/// One source sample: the first tap at (`x`, `y`) of pyramid level `level`, sub-pixel phases
/// `fx`, `fy` in 1/256 pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub struct Entry {
    /// Column of the first tap (may be negative near the left edge).
    pub x: i16,
    /// Row of the first tap.
    pub y: i16,
    /// Horizontal phase.
    pub fx: u8,
    /// Vertical phase.
    pub fy: u8,
    /// A [`Kind`] as `u8`.
    pub kind: u8,
    /// Antialiasing pyramid level (0 = the source itself).
    pub level: u8,
}

impl Entry {
    pub(crate) const BACKGROUND: Entry = Entry { x: 0, y: 0, fx: 0, fy: 0, kind: Kind::Background as u8, level: 0 };

    /// The entry's kind.
    pub fn kind(&self) -> Kind {
        Kind::from_u8(self.kind).unwrap_or(Kind::Background)
    }
}

/// The second sample of a blended output pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlendEntry {
    /// Output pixel index (row-major).
    pub index: u32,
    /// The second sample.
    pub second: Entry,
    /// Weight of the first sample in 1/256 (0..=256).
    pub weight: u16,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The SIMD code reads entries as four 16-bit words (x, y, fx | fy << 8, kind | level << 8).
    #[test]
    fn entry_is_eight_bytes_in_field_order() {
        assert_eq!(std::mem::size_of::<Entry>(), 8);
        assert_eq!(std::mem::align_of::<Entry>(), 2);
        assert_eq!(std::mem::offset_of!(Entry, y), 2);
        assert_eq!(std::mem::offset_of!(Entry, fx), 4);
        assert_eq!(std::mem::offset_of!(Entry, level), 7);
    }

    #[test]
    fn kinds_round_trip_and_unknown_bytes_are_refused() {
        for k in [Kind::Interior, Kind::Edge, Kind::Background, Kind::Blend] {
            assert_eq!(Kind::from_u8(k as u8), Some(k));
        }
        assert_eq!(Kind::from_u8(4), None);
        assert_eq!(Entry { kind: 9, ..Entry::default() }.kind(), Kind::Background);
    }
}
