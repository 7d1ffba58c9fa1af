//! The 29-bit identifier in the SAE J1939 layout.
//!
//! ```text
//!  28..26    25   24   23..16   15..8                       7..0
//! priority | EDP | DP |   PF   |  PS (DA if PF < 240, else GE) | SA
//! ```
//!
//! PGN = EDP:DP:PF:PS for PDU2 (PF >= 240) and EDP:DP:PF:00 for PDU1, where
//! PS carries the destination address instead. All our PGNs are
//! proprietary: Proprietary A (0xEF00, PDU1, peer-to-peer) for setpoints so
//! each ECU's hardware filter can accept only frames addressed to it, and
//! Proprietary B (0xFF00..=0xFFFF, PDU2, broadcast) for everything else, the
//! group extension telling the messages apart.

use embedded_can::ExtendedId;

/// Proprietary A: destination-specific, PDU1.
pub const PGN_PROPRIETARY_A: u32 = 0xEF00;

/// The fields of a J1939 identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct J1939Id {
    /// 0 (highest) ..= 7 (lowest). Arbitration compares it first.
    pub priority: u8,
    /// Extended data page + data page (2 bits). Always 0 in this protocol.
    pub page: u8,
    /// PDU format.
    pub pf: u8,
    /// PDU specific: destination address (PDU1) or group extension (PDU2).
    pub ps: u8,
    /// Source address.
    pub sa: u8,
}

impl J1939Id {
    /// Splits a raw 29-bit identifier.
    pub const fn from_raw(raw: u32) -> Self {
        Self {
            priority: ((raw >> 26) & 0x7) as u8,
            page: ((raw >> 24) & 0x3) as u8,
            pf: ((raw >> 16) & 0xFF) as u8,
            ps: ((raw >> 8) & 0xFF) as u8,
            sa: (raw & 0xFF) as u8,
        }
    }

    /// Packs to a raw 29-bit identifier (fields are masked to their width).
    pub const fn to_raw(self) -> u32 {
        ((self.priority as u32 & 0x7) << 26)
            | ((self.page as u32 & 0x3) << 24)
            | ((self.pf as u32) << 16)
            | ((self.ps as u32) << 8)
            | self.sa as u32
    }

    /// As an `embedded-can` extended ID (always valid: to_raw is 29 bits).
    pub fn to_id(self) -> ExtendedId {
        // to_raw masks every field, so the value is < 2^29 and new() is Some;
        // ZERO is an unreachable fallback that keeps this free of panics.
        ExtendedId::new(self.to_raw()).unwrap_or(ExtendedId::ZERO)
    }

    /// PDU1 (peer-to-peer, PS = destination) when PF < 240.
    pub const fn is_pdu1(self) -> bool {
        self.pf < 240
    }

    /// The parameter group number (18 bits).
    pub const fn pgn(self) -> u32 {
        let base = ((self.page as u32) << 16) | ((self.pf as u32) << 8);
        if self.is_pdu1() {
            base
        } else {
            base | self.ps as u32
        }
    }

    /// Destination address for PDU1, `None` for broadcast PDU2.
    pub const fn destination(self) -> Option<u8> {
        if self.is_pdu1() {
            Some(self.ps)
        } else {
            None
        }
    }
}
