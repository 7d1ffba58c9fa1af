//! CRC-8 SAE J1850 as used by AUTOSAR E2E profiles 1 and 2.
//!
//! Polynomial 0x1D (x^8 + x^4 + x^3 + x^2 + 1), initial value 0xFF, final
//! XOR 0xFF, no reflection; check value over ASCII "123456789" is 0x4B.
//! It detects every burst error of up to 8 bits. The CAN CRC-15 underneath
//! already protects the wire; this CRC is there for the faults the CAN layer
//! cannot see: software and queue mix-ups, gateways, a node masquerading as
//! another, corruption between the controller and the application.

/// The lookup table, built at compile time so no RAM initialisation is needed.
const TABLE: [u8; 256] = build_table();

const fn build_table() -> [u8; 256] {
    let mut table = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x80 != 0 {
                (c << 1) ^ 0x1D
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

/// Raw register update (no init, no final XOR) so callers can chain slices.
fn update(mut crc: u8, bytes: &[u8]) -> u8 {
    for b in bytes {
        crc = TABLE[usize::from(crc ^ b)];
    }
    crc
}

/// CRC-8 SAE J1850 of one byte slice.
pub fn crc8_j1850(bytes: &[u8]) -> u8 {
    update(0xFF, bytes) ^ 0xFF
}

/// The E2E CRC: over the data ID (low byte, then high byte, as AUTOSAR
/// profile 1 "both bytes"), then the payload bytes 1..8 (byte 0 holds the CRC).
///
/// The data ID is never transmitted; it is what the receiver *expects* the
/// frame to be. A frame of another message (a boom setpoint arriving where a
/// stick setpoint is expected, a feedback frame routed to a setpoint
/// consumer, a frame of a stale software build) was sealed with a different
/// data ID, so its CRC differs from the one the receiver computes. Because
/// the CRC is linear, that difference does not depend on the payload at all:
/// it is the CRC register contribution of `id_a XOR id_b`, and for two IDs
/// that differ only within one byte it is never zero (a degree-8 generator
/// with a constant term cannot divide a nonzero polynomial of degree < 8).
/// Our data IDs (see [`crate::spec::data_id`]) differ only in their low
/// byte, so mix-ups are detected with certainty, not just with 1 - 2^-8.
pub fn e2e_crc(data_id: u16, payload_after_crc: &[u8]) -> u8 {
    let id = data_id.to_le_bytes();
    update(update(0xFF, &id), payload_after_crc) ^ 0xFF
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value_matches_autosar() {
        // AUTOSAR SWS CRC Library, CRC8 SAE J1850 check value.
        assert_eq!(crc8_j1850(b"123456789"), 0x4B);
        // AUTOSAR test vectors.
        assert_eq!(crc8_j1850(&[0x00, 0x00, 0x00, 0x00]), 0x59);
        assert_eq!(crc8_j1850(&[0xF2, 0x01, 0x83]), 0x37);
        assert_eq!(crc8_j1850(&[0xFF, 0xFF, 0xFF, 0xFF]), 0x74);
    }

    #[test]
    fn data_id_is_part_of_the_crc() {
        let payload = [1, 2, 3, 4, 5, 6, 7];
        assert_ne!(e2e_crc(0x0A11, &payload), e2e_crc(0x0A12, &payload));
    }
}
