//! CRC-32 (IEEE 802.3, reflected, as zlib computes it) for the model file's integrity check.

// Four bits per lookup: a 64-byte table instead of the byte-wise 1 KB one, which is a
// microcontroller's flash (the embedded-only firmware checks every frame's CRC); two lookups a
// byte are still far cheaper than anything else a frame or a model load costs.
const fn make_table() -> [u32; 16] {
    let mut table = [0u32; 16];
    let mut i = 0;
    while i < 16 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 4 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

static TABLE: [u32; 16] = make_table();

/// CRC-32 of `data`.
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        c = TABLE[(c & 0xf) as usize] ^ (c >> 4);
        c = TABLE[(c & 0xf) as usize] ^ (c >> 4);
    }
    !c
}

#[cfg(test)]
mod tests {
    #[test]
    fn check_value() {
        // The standard check value of CRC-32/ISO-HDLC.
        assert_eq!(super::crc32(b"123456789"), 0xcbf4_3926);
        assert_eq!(super::crc32(b""), 0);
    }
}
