//! EMCY (emergency) messages, COB-ID `0x080 + node`: error code (CiA 301 / 402), error
//! register (0x1001) and five manufacturer bytes.

use std::fmt;

/// A decoded emergency message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Emcy {
    /// Emergency error code (0x0000: error reset / no error).
    pub code: u16,
    /// Error register (object 0x1001) bits: 0 generic, 1 current, 2 voltage, 3 temperature,
    /// 4 communication, 5 device profile, 7 manufacturer.
    pub register: u8,
    /// Manufacturer-specific error field.
    pub manufacturer: [u8; 5],
}

impl Emcy {
    /// Decodes the 8-byte payload; `None` for other lengths.
    pub fn decode(data: &[u8]) -> Option<Self> {
        let b: &[u8; 8] = data.try_into().ok()?;
        let mut manufacturer = [0; 5];
        manufacturer.copy_from_slice(&b[3..8]);
        Some(Self {
            code: u16::from_le_bytes([b[0], b[1]]),
            register: b[2],
            manufacturer,
        })
    }

    /// The 8-byte payload.
    pub fn encode(&self) -> [u8; 8] {
        let c = self.code.to_le_bytes();
        let m = self.manufacturer;
        [c[0], c[1], self.register, m[0], m[1], m[2], m[3], m[4]]
    }

    /// `true` for the "error reset or no error" message (code 0x0000).
    pub const fn is_reset(&self) -> bool {
        self.code == 0
    }

    /// A name for common codes (CiA 301 table 21 and CiA 402 annex), by exact code first and
    /// then by its class (high byte).
    pub const fn name(&self) -> &'static str {
        match self.code {
            0x0000 => "error reset or no error",
            0x2310 => "continuous over-current",
            0x2320 => "short circuit at outputs",
            0x3210 => "DC link over-voltage",
            0x3220 => "DC link under-voltage",
            0x4210 => "excess temperature device",
            0x4310 => "excess temperature drive",
            0x5441 => "safe torque off active",
            0x7121 => "motor blocked",
            0x7305 => "incremental sensor 1 fault",
            0x8110 => "CAN overrun (objects lost)",
            0x8120 => "CAN in error passive mode",
            0x8130 => "life guard error or heartbeat error",
            0x8140 => "recovered from bus off",
            0x8210 => "PDO not processed due to length error",
            0x8611 => "following error",
            0x8612 => "reference limit",
            _ => match self.code >> 8 {
                0x10 => "generic error",
                0x20..=0x23 => "current error",
                0x30..=0x33 => "voltage error",
                0x40..=0x43 => "temperature error",
                0x50 => "device hardware error",
                0x60..=0x63 => "device software error",
                0x70 => "additional modules error",
                0x71 => "motor error",
                0x73 => "sensor error",
                0x80..=0x82 => "monitoring / communication error",
                0x86 => "control error",
                0x90 => "external error",
                0xF0 => "additional functions error",
                0xFF => "device specific error",
                _ => "unknown error code",
            },
        }
    }
}

impl fmt::Display for Emcy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "EMCY {:#06x} ({}), error register {:#04x}",
            self.code,
            self.name(),
            self.register
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_and_name() {
        let e = Emcy::decode(&[0x10, 0x23, 0x03, 1, 2, 3, 4, 5]).unwrap();
        assert_eq!(e.code, 0x2310);
        assert_eq!(e.register, 0x03);
        assert_eq!(e.name(), "continuous over-current");
        assert_eq!(Emcy::decode(&e.encode()), Some(e));
        assert_eq!(
            Emcy {
                code: 0x2399,
                register: 1,
                manufacturer: [0; 5]
            }
            .name(),
            "current error"
        );
        assert!(Emcy::decode(&[0; 7]).is_none());
        assert!(e.to_string().contains("0x2310 (continuous over-current)"));
    }
}
