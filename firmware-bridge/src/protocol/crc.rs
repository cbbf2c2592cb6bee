//! CRC-8/SAE-J1850, the checksum in byte 7 of every frame.

use super::FRAME_LEN;

const CRC8_POLY: u8 = 0x1D;
const CRC8_TABLE: [u8; 256] = crc8_table();

const fn crc8_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ CRC8_POLY
            } else {
                c << 1
            };
            bit += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

/// CRC-8/SAE-J1850 of `bytes` (check value of `b"123456789"`: 0x4B).
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    crc8_update(0xFF, bytes) ^ 0xFF
}

fn crc8_update(mut crc: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        crc = CRC8_TABLE[(crc ^ b) as usize];
    }
    crc
}

/// The CRC a frame with identifier `id` carries in byte 7: over the id (little-endian) and
/// data bytes 0–6.
pub fn frame_crc(id: u16, data: &[u8; FRAME_LEN]) -> u8 {
    let crc = crc8_update(0xFF, &id.to_le_bytes());
    crc8_update(crc, &data[..FRAME_LEN - 1]) ^ 0xFF
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_sae_j1850_check_value() {
        // The catalogue's check value for CRC-8/SAE-J1850.
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
        assert_eq!(crc8_sae_j1850(b""), 0x00);
    }
}
