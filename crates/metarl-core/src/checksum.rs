//! CRC-32 checksums in the two flavours metarl's file formats need: IEEE 802.3 as zlib
//! computes it (checkpoints), through `crc32fast` (SIMD-accelerated, the crate png and flate2
//! already use), and Castagnoli's CRC-32C (TensorBoard's TFRecord framing).
//!
//! `crc32fast` computes only the IEEE polynomial, which is the one checkpoints have always
//! used, so every existing checkpoint verifies unchanged. CRC-32C keeps a small table here:
//! it only frames TensorBoard records of a few dozen bytes, where speed does not matter, and a
//! crate for it would be one more build dependency for that alone.

/// A streaming CRC-32 over one of the two polynomials.
#[derive(Clone, Debug)]
pub struct Crc32(Flavour);

#[derive(Clone, Debug)]
enum Flavour {
    Ieee(crc32fast::Hasher),
    Castagnoli(u32),
}

const fn castagnoli_table() -> [u32; 256] {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0x82F6_3B78 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

static CASTAGNOLI: [u32; 256] = castagnoli_table();

impl Crc32 {
    /// CRC-32 as zlib (and Python's `zlib.crc32`) computes it.
    pub fn ieee() -> Self {
        Crc32(Flavour::Ieee(crc32fast::Hasher::new()))
    }

    /// CRC-32C (Castagnoli), as TFRecord uses.
    pub fn castagnoli() -> Self {
        Crc32(Flavour::Castagnoli(!0))
    }

    /// Feeds bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        match &mut self.0 {
            Flavour::Ieee(h) => h.update(bytes),
            Flavour::Castagnoli(c) => {
                for &b in bytes {
                    *c = (*c >> 8) ^ CASTAGNOLI[((*c ^ b as u32) & 0xff) as usize];
                }
            }
        }
    }

    /// The checksum of everything fed so far.
    pub fn finish(&self) -> u32 {
        match &self.0 {
            Flavour::Ieee(h) => h.clone().finalize(),
            Flavour::Castagnoli(c) => !c,
        }
    }
}

/// CRC-32 (zlib) of a byte string.
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

/// CRC-32C (Castagnoli) of a byte string.
pub fn crc32c(data: &[u8]) -> u32 {
    let mut c = Crc32::castagnoli();
    c.update(data);
    c.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_check_values() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    /// The slicing-by-8 IEEE table this module computed before `crc32fast`, bit by bit: the
    /// checksums of checkpoints written then must still verify.
    fn old_ieee(data: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in data {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    #[test]
    fn streaming_equals_one_shot_and_the_old_checksum_across_chunk_boundaries() {
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 31 % 251) as u8).collect();
        for split in [0, 1, 7, 8, 9, 500, 999] {
            for (mut c, one) in [
                (Crc32::ieee(), crc32(&data)),
                (Crc32::castagnoli(), crc32c(&data)),
            ] {
                c.update(&data[..split]);
                c.update(&data[split..]);
                assert_eq!(c.finish(), one, "split {split}");
            }
        }
        assert_eq!(crc32(&data), old_ieee(&data));
    }
}
