//! Pixel buffers: one plane of 8-bit samples with 1–4 interleaved channels (packed RGB for
//! still images, single-channel planes for Y, U and V of video frames). A plane's bytes are
//! either its own or shared, read-only, with the decoder that produced them, so a decoded
//! frame reaches the remap without being copied.

use std::sync::Arc;

/// Bytes owned by something else (a decoded video frame) that a plane may read without
/// copying them. The bytes must not change while the holder is alive.
pub trait SharedSamples: Send + Sync {
    /// The bytes, rows packed.
    fn samples(&self) -> &[u8];
}

/// The bytes of a plane: its own, or shared read-only (see [`SharedSamples`]). Reads see a
/// `[u8]`; the first write to shared bytes copies them (copy on write).
pub struct Samples(Store);

enum Store {
    Owned(Vec<u8>),
    Shared(Arc<dyn SharedSamples>),
    /// Owned, and given back to [`POOL`] when dropped.
    Recycled(Vec<u8>),
}

impl Clone for Samples {
    fn clone(&self) -> Self {
        match &self.0 {
            Store::Owned(v) | Store::Recycled(v) => Self(Store::Owned(v.clone())),
            Store::Shared(s) => Self(Store::Shared(s.clone())),
        }
    }
}

impl Drop for Samples {
    fn drop(&mut self) {
        if let Store::Recycled(v) = &mut self.0 {
            give_back(std::mem::take(v));
        }
    }
}

/// Output buffers given back by dropped planes, for the next frame's planes: a fresh
/// allocation of a few megabytes costs the kernel a page fault per 4 KiB every frame (with
/// four views, more than a tenth of the remap's time). Bounded by [`POOL_BYTES`].
static POOL: std::sync::Mutex<Vec<Vec<u8>>> = std::sync::Mutex::new(Vec::new());

/// Most bytes the pool keeps.
const POOL_BYTES: usize = 256 << 20;

/// Smallest buffer worth keeping (smaller ones come from the allocator's own free lists).
const POOL_MIN: usize = 256 << 10;

fn give_back(v: Vec<u8>) {
    if v.capacity() < POOL_MIN {
        return;
    }
    if let Ok(mut pool) = POOL.lock() {
        let held: usize = pool.iter().map(Vec::capacity).sum();
        if held + v.capacity() <= POOL_BYTES {
            pool.push(v);
        }
    }
}

/// A buffer of capacity `len` from the pool, holding what it held, when the pool has one.
fn pooled(len: usize) -> Option<Vec<u8>> {
    (len >= POOL_MIN)
        .then(|| {
            POOL.lock().ok().and_then(|mut p| p.iter().position(|v| v.capacity() == len).map(|i| p.swap_remove(i)))
        })
        .flatten()
}

impl Samples {
    /// Bytes another owner keeps alive.
    pub fn shared(bytes: Arc<dyn SharedSamples>) -> Self {
        Self(Store::Shared(bytes))
    }

    /// True when the bytes are shared rather than owned.
    pub fn is_shared(&self) -> bool {
        matches!(self.0, Store::Shared(_))
    }
}

impl From<Vec<u8>> for Samples {
    fn from(v: Vec<u8>) -> Self {
        Self(Store::Owned(v))
    }
}

impl FromIterator<u8> for Samples {
    fn from_iter<I: IntoIterator<Item = u8>>(iter: I) -> Self {
        Self(Store::Owned(iter.into_iter().collect()))
    }
}

impl std::ops::Deref for Samples {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match &self.0 {
            Store::Owned(v) | Store::Recycled(v) => v,
            Store::Shared(s) => s.samples(),
        }
    }
}

impl std::ops::DerefMut for Samples {
    fn deref_mut(&mut self) -> &mut [u8] {
        if let Store::Shared(s) = &self.0 {
            self.0 = Store::Owned(s.samples().to_vec());
        }
        match &mut self.0 {
            Store::Owned(v) | Store::Recycled(v) => v,
            // Made owned just above.
            Store::Shared(_) => &mut [],
        }
    }
}

impl<'a> IntoIterator for &'a Samples {
    type Item = &'a u8;
    type IntoIter = std::slice::Iter<'a, u8>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl AsRef<[u8]> for Samples {
    fn as_ref(&self) -> &[u8] {
        self
    }
}

impl PartialEq for Samples {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl Eq for Samples {}

impl std::fmt::Debug for Samples {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} bytes{}", self.len(), if self.is_shared() { " (shared)" } else { "" })
    }
}

/// A `width` × `height` buffer of `channels` interleaved 8-bit samples, rows packed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plane {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Interleaved samples per pixel (1 to 4).
    pub channels: u8,
    /// `width × height × channels` bytes, row after row.
    pub data: Samples,
}

impl Plane {
    /// A plane filled with `fill` (one value per channel).
    pub fn filled(width: u32, height: u32, fill: &[u8]) -> Self {
        let channels = fill.len() as u8;
        let n = width as usize * height as usize;
        let data = match fill {
            [v] => vec![*v; n],
            _ => fill.repeat(n),
        };
        Self { width, height, channels, data: data.into() }
    }

    /// A `width` × `height` plane of `channels` samples whose bytes are whatever its buffer
    /// held: one given back by an earlier plane of that size, or zeros. For outputs that write
    /// every sample (the remap's), which so skip filling megabytes they overwrite at once.
    pub fn for_overwrite(width: u32, height: u32, channels: u8) -> Self {
        let len = width as usize * height as usize * channels as usize;
        let mut v = pooled(len).unwrap_or_default();
        if v.len() != len {
            v.clear();
            v.resize(len, 0);
        }
        Self { width, height, channels, data: Samples(Store::Recycled(v)) }
    }

    /// A plane around existing bytes; `None` when the length does not match.
    pub fn from_raw(width: u32, height: u32, channels: u8, data: Vec<u8>) -> Option<Self> {
        (data.len() == width as usize * height as usize * channels as usize && (1..=4).contains(&channels))
            .then_some(Self { width, height, channels, data: data.into() })
    }

    /// Bytes per row.
    pub fn stride(&self) -> usize {
        self.width as usize * self.channels as usize
    }

    /// The samples of pixel (x, y).
    pub fn pixel(&self, x: u32, y: u32) -> &[u8] {
        let c = self.channels as usize;
        let i = (y as usize * self.width as usize + x as usize) * c;
        &self.data[i..i + c]
    }

    /// Halves the plane with a 2×2 box filter (rounded), the next level of an antialiasing
    /// pyramid. Width and height must be even.
    pub fn half(&self) -> Plane {
        let (w, h, c) = (self.width as usize / 2, self.height as usize / 2, self.channels as usize);
        let stride = self.stride();
        let mut data = vec![0u8; w * h * c];
        if w * c > 0 {
            // Rows in parallel (a 4K frame's level is a few milliseconds of one core); one
            // channel, the usual case of video planes, in a loop the compiler vectorises.
            use rayon::prelude::*;
            data.par_chunks_exact_mut(w * c).enumerate().for_each(|(y, row)| {
                let r0 = &self.data[2 * y * stride..(2 * y + 1) * stride];
                let r1 = &self.data[(2 * y + 1) * stride..(2 * y + 2) * stride];
                if c == 1 {
                    for (x, out) in row.iter_mut().enumerate() {
                        let s = r0[2 * x] as u32 + r0[2 * x + 1] as u32 + r1[2 * x] as u32 + r1[2 * x + 1] as u32;
                        *out = ((s + 2) >> 2) as u8;
                    }
                    return;
                }
                for x in 0..w {
                    for k in 0..c {
                        let i = 2 * x * c + k;
                        let s = r0[i] as u32 + r0[i + c] as u32 + r1[i] as u32 + r1[i + c] as u32;
                        row[x * c + k] = ((s + 2) >> 2) as u8;
                    }
                }
            });
        }
        Plane { width: w as u32, height: h as u32, channels: self.channels, data: data.into() }
    }

    /// The plane shrunk to `w`×`h` (at most its own size, at least 1×1), each output pixel
    /// the rounded mean of the whole source pixels it covers (`⌊i·W/w⌋ … ⌊(i+1)·W/w⌋` across,
    /// the same down): a picture to look at (the workstation's source picture), never one kept.
    pub fn shrink(&self, w: u32, h: u32) -> Plane {
        let (sw, sh, c) = (self.width as usize, self.height as usize, self.channels as usize);
        let (w, h) = (w.clamp(1, self.width.max(1)) as usize, h.clamp(1, self.height.max(1)) as usize);
        let span = |i: usize, n: usize, of: usize| (i * of / n, ((i + 1) * of / n).max(i * of / n + 1));
        let across: Vec<(usize, usize)> = (0..w).map(|i| span(i, w, sw)).collect();
        let stride = self.stride();
        let mut data = vec![0u8; w * h * c];
        if sw * sh * c > 0 {
            use rayon::prelude::*;
            data.par_chunks_exact_mut(w * c).enumerate().for_each(|(j, row)| {
                let (y0, y1) = span(j, h, sh);
                let mut sums = vec![0u32; sw * c];
                for y in y0..y1 {
                    for (s, &b) in sums.iter_mut().zip(&self.data[y * stride..y * stride + sw * c]) {
                        *s += b as u32;
                    }
                }
                for (i, &(x0, x1)) in across.iter().enumerate() {
                    let n = ((x1 - x0) * (y1 - y0)) as u32;
                    for k in 0..c {
                        let s: u32 = (x0..x1).map(|x| sums[x * c + k]).sum();
                        row[i * c + k] = ((s + n / 2) / n) as u8;
                    }
                }
            });
        }
        Plane { width: w as u32, height: h as u32, channels: self.channels, data: data.into() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each shrunk pixel is the mean of the pixels it covers: exact on a picture of 3×2
    /// blocks of one value each, and a uniform picture stays uniform at any size.
    #[test]
    fn a_shrunk_plane_averages_what_each_pixel_covers() {
        let (w, h) = (12u32, 8u32);
        let blocks: Vec<u8> = (0..h).flat_map(|y| (0..w).map(move |x| ((x / 3) * 40 + (y / 2) * 7) as u8)).collect();
        let p = Plane { width: w, height: h, channels: 1, data: blocks.into() };
        let s = p.shrink(4, 4);
        for y in 0..4 {
            for x in 0..4 {
                assert_eq!(s.data[(y * 4 + x) as usize], (x * 40 + y * 7) as u8, "({x}, {y})");
            }
        }
        let flat = Plane { width: 3840, height: 1920, channels: 3, data: vec![77u8; 3840 * 1920 * 3].into() };
        let t = flat.shrink(1024, 512);
        assert_eq!((t.width, t.height, t.data.len()), (1024, 512, 1024 * 512 * 3));
        assert!(t.data.iter().all(|&b| b == 77));
        // Mixed: 0 and 255 alternating columns shrink by 2 to the rounded mean.
        let stripes: Vec<u8> = (0..16).map(|i| if i % 2 == 0 { 0 } else { 255 }).collect();
        let q = Plane { width: 16, height: 1, channels: 1, data: stripes.into() }.shrink(8, 1);
        assert!(q.data.iter().all(|&b| b == 128), "{:?}", &q.data[..]);
    }

    #[test]
    fn planes_for_overwrite_reuse_dropped_buffers_and_clones_keep_their_own() {
        // A size no other test uses: the pool is shared by the whole process.
        let (w, h) = (1023u32, 513u32);
        let mut p = Plane::for_overwrite(w, h, 1);
        assert_eq!(p.data.len(), (w * h) as usize);
        p.data.iter_mut().for_each(|v| *v = 200);
        let (at, copy) = (p.data.as_ptr(), p.clone());
        drop(p);
        let q = Plane::for_overwrite(w, h, 1);
        assert_eq!(q.data.as_ptr(), at, "the dropped plane's buffer is used again");
        assert!(q.data.iter().all(|&v| v == 200), "and holds what it held");
        assert!(copy.data.iter().all(|&v| v == 200), "a clone keeps its own bytes");
        let rgb = Plane::for_overwrite(w, h / 2, 3);
        assert_eq!(rgb.data.len(), (w * (h / 2) * 3) as usize);
    }
}
