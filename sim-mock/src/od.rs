//! A small object dictionary for the simulated drives: entries with access rights, a fixed
//! length (or a variable one for visible strings) and a "mappable" flag.

use std::collections::BTreeMap;

use vca_hw_drivers::canopen::{AbortCode, ObjectAddr};

/// Access rights of an entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Read only (the drive updates it).
    Ro,
    /// Read and write.
    Rw,
    /// Write only.
    Wo,
    /// Constant.
    Const,
}

/// One entry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Entry {
    /// Access.
    pub access: Access,
    /// May be mapped into a PDO.
    pub mappable: bool,
    /// `true` for a visible string (any length); otherwise writes must match `data.len()`.
    pub variable: bool,
    /// The value, little-endian.
    pub data: Vec<u8>,
}

/// The dictionary: `(index, sub)` -> entry.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ObjectDictionary {
    entries: BTreeMap<(u16, u8), Entry>,
}

impl ObjectDictionary {
    /// An empty dictionary.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an integer entry of `len` bytes (1, 2 or 4).
    pub fn add(
        &mut self,
        index: u16,
        sub: u8,
        access: Access,
        mappable: bool,
        len: usize,
        value: u32,
    ) {
        let data = value.to_le_bytes()[..len].to_vec();
        self.entries.insert(
            (index, sub),
            Entry {
                access,
                mappable,
                variable: false,
                data,
            },
        );
    }

    /// Adds a visible string.
    pub fn add_string(&mut self, index: u16, sub: u8, access: Access, value: &str) {
        let data = value.as_bytes().to_vec();
        self.entries.insert(
            (index, sub),
            Entry {
                access,
                mappable: false,
                variable: true,
                data,
            },
        );
    }

    /// The entry at `addr`.
    pub fn entry(&self, addr: ObjectAddr) -> Option<&Entry> {
        self.entries.get(&(addr.index, addr.sub))
    }

    fn missing(&self, addr: ObjectAddr) -> AbortCode {
        if self
            .entries
            .range((addr.index, 0)..=(addr.index, u8::MAX))
            .next()
            .is_some()
        {
            AbortCode::NO_SUB_INDEX
        } else {
            AbortCode::NO_OBJECT
        }
    }

    /// An SDO read.
    ///
    /// # Errors
    /// The abort code: no object / sub-index, write only.
    pub fn read(&self, addr: ObjectAddr) -> Result<&[u8], AbortCode> {
        let e = self.entry(addr).ok_or_else(|| self.missing(addr))?;
        if e.access == Access::Wo {
            return Err(AbortCode::WRITE_ONLY);
        }
        Ok(&e.data)
    }

    /// Checks that an SDO write of `len` bytes is allowed (exists, writable, right length).
    ///
    /// # Errors
    /// The abort code.
    pub fn check_write(&self, addr: ObjectAddr, len: usize) -> Result<(), AbortCode> {
        let e = self.entry(addr).ok_or_else(|| self.missing(addr))?;
        if matches!(e.access, Access::Ro | Access::Const) {
            return Err(AbortCode::READ_ONLY);
        }
        if !e.variable && e.data.len() != len {
            return Err(if len > e.data.len() {
                AbortCode::TOO_LONG
            } else {
                AbortCode::TOO_SHORT
            });
        }
        Ok(())
    }

    /// Stores a value without access checks (the drive's own updates, PDO reception).
    /// Unknown addresses are ignored; fixed-length entries keep their length.
    pub fn set(&mut self, addr: ObjectAddr, data: &[u8]) {
        if let Some(e) = self.entries.get_mut(&(addr.index, addr.sub)) {
            if e.variable {
                e.data = data.to_vec();
            } else {
                let n = e.data.len().min(data.len());
                e.data[..n].copy_from_slice(&data[..n]);
            }
        }
    }

    /// Stores an integer (low bytes of `value`).
    pub fn set_u32(&mut self, index: u16, sub: u8, value: u32) {
        self.set(ObjectAddr::new(index, sub), &value.to_le_bytes());
    }

    /// Reads an integer entry zero-extended (0 when absent).
    pub fn get_u32(&self, index: u16, sub: u8) -> u32 {
        self.entry(ObjectAddr::new(index, sub)).map_or(0, |e| {
            let mut b = [0u8; 4];
            let n = e.data.len().min(4);
            b[..n].copy_from_slice(&e.data[..n]);
            u32::from_le_bytes(b)
        })
    }

    /// Restores every entry with `index` in `range` from `defaults`.
    pub fn restore(&mut self, defaults: &Self, range: std::ops::RangeInclusive<u16>) {
        for (k, v) in &defaults.entries {
            if range.contains(&k.0) {
                self.entries.insert(*k, v.clone());
            }
        }
    }
}
