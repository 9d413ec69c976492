//! CRC-32 (IEEE 802.3, reflected polynomial `0xEDB88320`, the one of zlib,
//! PNG and Ethernet) with a table built at compile time (1 KiB of flash).

/// The byte-at-a-time table, computed by `const fn`.
const TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

/// A running CRC-32.
#[derive(Clone, Copy, Debug)]
pub struct Crc32(u32);

impl Default for Crc32 {
    fn default() -> Self {
        Crc32::new()
    }
}

impl Crc32 {
    /// The initial state.
    pub const fn new() -> Self {
        Crc32(0xFFFF_FFFF)
    }

    /// Feed bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut c = self.0;
        for &b in bytes {
            c = TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
        }
        self.0 = c;
    }

    /// The CRC of everything fed so far.
    pub const fn finish(self) -> u32 {
        self.0 ^ 0xFFFF_FFFF
    }
}

/// CRC-32 of a byte string.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = Crc32::new();
    c.update(bytes);
    c.finish()
}

/// CRC-32 of `data[..data_len]`, for firmware that checks its own flash records.
#[no_mangle]
pub unsafe extern "C" fn bf_crc32(
    data: *const u8,
    data_len: usize,
    out: *mut u32,
) -> super::bf_status {
    super::status((|| {
        // SAFETY: the caller guarantees `data_len` readable bytes at `data`.
        let bytes = unsafe { super::slice(data, data_len) }?;
        // SAFETY: the caller guarantees `out` is writable.
        unsafe { super::put(out, crc32(bytes)) }
    })())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_of_123456789_is_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn crc32_matches_a_bitwise_reference_and_is_streamable() {
        // Bit-at-a-time definition, independent of the table.
        fn bitwise(bytes: &[u8]) -> u32 {
            let mut c = 0xFFFF_FFFFu32;
            for &b in bytes {
                c ^= u32::from(b);
                for _ in 0..8 {
                    c = (c >> 1) ^ (0xEDB8_8320 & (c & 1).wrapping_neg());
                }
            }
            !c
        }
        let data: [u8; 300] = core::array::from_fn(|i| (i * 37 + 11) as u8);
        assert_eq!(crc32(&data), bitwise(&data));
        assert_eq!(crc32(&[]), 0);
        let mut s = Crc32::new();
        s.update(&data[..123]);
        s.update(&data[123..]);
        assert_eq!(s.finish(), crc32(&data));
    }
}
