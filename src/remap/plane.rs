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
}

#[cfg(test)]
mod tests {
    use super::*;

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
