//! The durable image of a learner: versioned, little-endian, CRC-32-checked.
//!
//! ```text
//! offset  size  field
//!      0     4  magic "BFLI"
//!      4     2  format version (1)
//!      6     2  reserved, 0
//!      8     4  total length in bytes (60 + 4 N)
//!     12     4  N, the number of hypotheses
//!     16     4  cells of the world
//!     20     4  CRC-32 of the configuration (world and hypotheses)
//!     24    16  beta per feedback type (f32 x 4)
//!     40    16  observations per feedback type (u32 x 4)
//!     56   4 N  log-weights (f32 x N)
//! 56+4N     4  CRC-32 of bytes 0 .. 56 + 4 N
//! ```
//! The hypotheses themselves are not stored (they are configuration, and
//! would quadruple the image): the image records their CRC, and loads only
//! into a learner initialised with the same world and hypotheses.

use super::{bf_status, FfiResult};
use crate::crc32::{crc32, Crc32};
use betafit::math;

/// "BFLI".
pub const MAGIC: [u8; 4] = *b"BFLI";
/// The current format version.
pub const VERSION: u16 = 1;
/// Bytes before the log-weights.
pub const HEADER: usize = 56;

/// Length of the image of a learner with `n` hypotheses.
pub const fn image_len(n: usize) -> usize {
    HEADER + 4 * n + 4
}

/// What an image holds besides the log-weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Header {
    /// Hypotheses.
    pub n: u32,
    /// Cells of the world.
    pub cells: u32,
    /// CRC-32 of the configuration.
    pub config_crc: u32,
    /// Beta per feedback type.
    pub betas: [f32; 4],
    /// Observations per feedback type.
    pub counts: [u32; 4],
}

/// Write the image of `header` and `logw` into `out`; returns its length.
pub fn encode(header: &Header, logw: &[f32], out: &mut [u8]) -> FfiResult<usize> {
    let len = image_len(logw.len());
    let out = out.get_mut(..len).ok_or(bf_status::BufferTooSmall)?;
    let (body, tail) = out.split_at_mut(len - 4);
    let (head, weights) = body.split_at_mut(HEADER);
    let mut fields = head.chunks_exact_mut(4);
    let mut put = |bytes: [u8; 4]| {
        if let Some(d) = fields.next() {
            d.copy_from_slice(&bytes);
        }
    };
    put(MAGIC);
    let v = VERSION.to_le_bytes();
    put([v[0], v[1], 0, 0]);
    put((len as u32).to_le_bytes());
    put(header.n.to_le_bytes());
    put(header.cells.to_le_bytes());
    put(header.config_crc.to_le_bytes());
    for b in header.betas {
        put(b.to_bits().to_le_bytes());
    }
    for c in header.counts {
        put(c.to_le_bytes());
    }
    for (d, w) in weights.chunks_exact_mut(4).zip(logw) {
        d.copy_from_slice(&w.to_bits().to_le_bytes());
    }
    let crc = crc32(body);
    for (d, s) in tail.iter_mut().zip(crc.to_le_bytes()) {
        *d = s;
    }
    Ok(len)
}

fn word(image: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    if let Some(s) = image.get(at..at + 4) {
        b.copy_from_slice(s);
    }
    u32::from_le_bytes(b)
}

/// Check an image against the learner it is to be loaded into; returns the
/// header and the log-weight bytes (`4 N`). Every failure has its status:
/// too short or wrong recorded length, wrong magic, another version, a CRC
/// that does not match, another configuration, invalid contents.
pub fn decode<'a>(image: &'a [u8], expect: &Header) -> FfiResult<(Header, &'a [u8])> {
    if image.len() < 12 {
        return Err(bf_status::ImageLength);
    }
    if image.get(..4) != Some(&MAGIC[..]) {
        return Err(bf_status::BadImage);
    }
    if word(image, 4) & 0xFFFF != u32::from(VERSION) {
        return Err(bf_status::VersionMismatch);
    }
    if word(image, 8) as usize != image.len() || image.len() < HEADER + 4 {
        return Err(bf_status::ImageLength);
    }
    let body = image.len() - 4;
    if crc32(image.get(..body).unwrap_or(&[])) != word(image, body) {
        return Err(bf_status::CrcMismatch);
    }
    if word(image, 4) >> 16 != 0 {
        return Err(bf_status::BadImage);
    }
    let mut h = Header {
        n: word(image, 12),
        cells: word(image, 16),
        config_crc: word(image, 20),
        betas: [0.0; 4],
        counts: [0; 4],
    };
    for k in 0..4 {
        h.betas[k] = f32::from_bits(word(image, 24 + 4 * k));
        h.counts[k] = word(image, 40 + 4 * k);
    }
    if (h.n, h.cells, h.config_crc) != (expect.n, expect.cells, expect.config_crc) {
        return Err(bf_status::ConfigMismatch);
    }
    if image.len() != image_len(h.n as usize) {
        return Err(bf_status::BadImage);
    }
    if h.betas.iter().any(|&b| super::check_beta(b).is_err()) {
        return Err(bf_status::BadImage);
    }
    let weights = image.get(HEADER..body).ok_or(bf_status::BadImage)?;
    check_log_weights(
        weights
            .chunks_exact(4)
            .map(|c| word(c, 0))
            .map(f32::from_bits),
    )?;
    Ok((h, weights))
}

/// Log-weights that a learner can hold: no NaN or `+inf`, not all `-inf`,
/// normalised (`|ln sum exp| <= 1e-3`).
pub fn check_log_weights(w: impl Iterator<Item = f32> + Clone) -> FfiResult<()> {
    let mut m = f32::NEG_INFINITY;
    for x in w.clone() {
        if x.is_nan() || x == f32::INFINITY {
            return Err(bf_status::BadImage);
        }
        m = m.max(x);
    }
    if m == f32::NEG_INFINITY {
        return Err(bf_status::BadImage);
    }
    let s: f64 = w.map(|x| math::exp64(f64::from(x - m))).sum();
    let z = f64::from(m) + math::ln64(s);
    if z.abs() > 1.0e-3 {
        return Err(bf_status::BadImage);
    }
    Ok(())
}

/// CRC-32 of a configuration: the world's bytes, then the hypotheses' bits.
pub(crate) fn config_crc(world: &super::world::WorldRaw, thetas: &[glam::Vec4]) -> u32 {
    let mut c = Crc32::new();
    world.feed(&mut c);
    c.update(&(thetas.len() as u32).to_le_bytes());
    for t in thetas {
        for x in t.to_array() {
            c.update(&x.to_bits().to_le_bytes());
        }
    }
    c.finish()
}
