//! The register file: 64 Ki byte-addressed registers, big-endian multi-byte values, read-only
//! registers that ignore writes, defaults from the shared register map (`ccs`).

use ccs::{Access, Register};

/// The bytes of one sensor's registers.
#[derive(Clone)]
pub struct RegisterFile {
    bytes: Box<[u8; 0x1_0000]>,
    /// Writes to read-only registers (ignored).
    pub read_only_writes: u64,
    /// Writes to addresses outside the standard map and below the vendor range (stored).
    pub unknown_writes: u64,
}

impl std::fmt::Debug for RegisterFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RegisterFile")
            .field("read_only_writes", &self.read_only_writes)
            .field("unknown_writes", &self.unknown_writes)
            .finish_non_exhaustive()
    }
}

impl Default for RegisterFile {
    fn default() -> Self {
        Self::new()
    }
}

impl RegisterFile {
    /// Registers at their power-up defaults.
    pub fn new() -> Self {
        let mut r = Self {
            bytes: Box::new([0; 0x1_0000]),
            read_only_writes: 0,
            unknown_writes: 0,
        };
        r.reset();
        r
    }

    /// Every register back to its default (software reset).
    pub fn reset(&mut self) {
        self.bytes.fill(0);
        for &(reg, value) in ccs::DEFAULTS {
            self.set(reg, value);
        }
    }

    /// One byte.
    pub fn byte(&self, addr: u16) -> u8 {
        self.bytes[addr as usize]
    }

    /// A register's value.
    pub fn get(&self, reg: Register) -> u32 {
        let start = reg.addr as usize;
        let end = (start + reg.width as usize).min(self.bytes.len());
        reg.from_bytes(&self.bytes[start..end])
    }

    /// Set a register, read-only ones included (the sensor's own updates).
    pub fn set(&mut self, reg: Register, value: u32) {
        let (b, w) = reg.to_bytes(value);
        for (i, byte) in b[..w].iter().enumerate() {
            if let Some(slot) = self.bytes.get_mut(reg.addr as usize + i) {
                *slot = *byte;
            }
        }
    }

    /// A host write of one byte: ignored on read-only registers. Returns whether it was stored.
    pub fn write_byte(&mut self, addr: u16, value: u8) -> bool {
        match ccs::lookup(addr) {
            Some(r) if r.access == Access::ReadOnly => {
                self.read_only_writes += 1;
                false
            }
            Some(_) => {
                self.bytes[addr as usize] = value;
                true
            }
            None => {
                if addr < ccs::VENDOR_BASE {
                    self.unknown_writes += 1;
                }
                self.bytes[addr as usize] = value;
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ccs::reg;

    #[test]
    fn low_byte_write_changes_only_the_low_byte() {
        let mut r = RegisterFile::new();
        r.set(reg::COARSE_INTEGRATION_TIME, 0x1234);
        r.write_byte(0x0203, 0x56);
        assert_eq!(r.get(reg::COARSE_INTEGRATION_TIME), 0x1256);
    }

    #[test]
    fn read_only_registers_ignore_writes() {
        let mut r = RegisterFile::new();
        assert!(!r.write_byte(0x0016, 0x99));
        assert_eq!(r.get(reg::SENSOR_MODEL_ID), 0x0214);
        assert_eq!(r.read_only_writes, 1);
    }

    #[test]
    fn vendor_registers_are_stored() {
        let mut r = RegisterFile::new();
        assert!(r.write_byte(0x9300, 0x02));
        assert_eq!(r.byte(0x9300), 0x02);
        assert_eq!(r.unknown_writes, 0);
        r.write_byte(0x0220, 0x11);
        assert_eq!(
            r.unknown_writes, 1,
            "not in the map, below the vendor range: stored and counted"
        );
    }
}
