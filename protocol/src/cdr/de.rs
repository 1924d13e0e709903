//! serde `Deserializer` reading little-endian CDR (XCDR1), the inverse of [`super::ser`].
//!
//! Every read is bounds-checked and every length field is checked against both the configured
//! [`DecodeLimits`] and the bytes that remain, before anything is allocated: a 4-byte length
//! field can never make the decoder reserve more memory than the input could fill.

use serde::de::{self, DeserializeSeed, SeqAccess, Visitor};

use crate::error::DecodeError;

/// Bounds on what a decoder accepts, so hostile input cannot exhaust memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeLimits {
    /// Largest element count of any sequence (`T[]`), including `uint8[]` image data.
    pub max_sequence_len: u32,
    /// Largest byte length of any string, NUL included.
    pub max_string_len: u32,
}

impl DecodeLimits {
    /// Defaults: sequences up to 64 Mi elements (a 4096x4096 rgb16 image is 96 MiB, so this is
    /// generous for every topic we have), strings up to 64 KiB.
    pub const DEFAULT: DecodeLimits = DecodeLimits {
        max_sequence_len: 64 * 1024 * 1024,
        max_string_len: 64 * 1024,
    };
}

impl Default for DecodeLimits {
    fn default() -> Self {
        DecodeLimits::DEFAULT
    }
}

/// Reads CDR from a payload slice (the bytes after the encapsulation header).
pub(crate) struct Deserializer<'de> {
    input: &'de [u8],
    pos: usize,
    limits: DecodeLimits,
}

impl<'de> Deserializer<'de> {
    pub(crate) fn new(payload: &'de [u8], limits: DecodeLimits) -> Self {
        Deserializer {
            input: payload,
            pos: 0,
            limits,
        }
    }

    /// Bytes not consumed yet.
    pub(crate) fn remaining(&self) -> &'de [u8] {
        &self.input[self.pos..]
    }

    fn take(&mut self, n: usize) -> Result<&'de [u8], DecodeError> {
        let available = self.input.len() - self.pos;
        if n > available {
            return Err(DecodeError::Truncated {
                offset: self.pos,
                needed: n,
                available,
            });
        }
        let bytes = &self.input[self.pos..self.pos + n];
        self.pos += n;
        Ok(bytes)
    }

    fn align(&mut self, n: usize) -> Result<(), DecodeError> {
        let pad = (n - self.pos % n) % n;
        self.take(pad).map(|_| ())
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        self.align(N)?;
        let bytes = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// Reads a `u32` length and checks it against `max` and against the remaining bytes (each
    /// element takes at least one byte), returning it with the payload offset of the field.
    fn length(&mut self, max: u32) -> Result<(usize, usize), DecodeError> {
        self.align(4)?;
        let offset = self.pos;
        let len = u32::from_le_bytes(self.array::<4>()?);
        let remaining = self.input.len() - self.pos;
        if len > max {
            return Err(DecodeError::LengthTooLarge {
                offset,
                len: u64::from(len),
                max: u64::from(max),
            });
        }
        if len as usize > remaining {
            return Err(DecodeError::LengthTooLarge {
                offset,
                len: u64::from(len),
                max: remaining as u64,
            });
        }
        Ok((len as usize, offset))
    }

    fn string(&mut self) -> Result<&'de str, DecodeError> {
        let (len, offset) = self.length(self.limits.max_string_len)?;
        if len == 0 {
            // Not what ROS 2 writes (it always counts the NUL), but unambiguous: an empty string.
            return Ok("");
        }
        let bytes = self.take(len)?;
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(DecodeError::StringNotTerminated { offset });
        }
        std::str::from_utf8(text).map_err(|_| DecodeError::InvalidUtf8 { offset })
    }
}

macro_rules! primitive {
    ($name:ident, $visit:ident, $ty:ty) => {
        fn $name<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
            let v = <$ty>::from_le_bytes(self.array::<{ std::mem::size_of::<$ty>() }>()?);
            visitor.$visit(v)
        }
    };
}

impl<'de> de::Deserializer<'de> for &mut Deserializer<'de> {
    type Error = DecodeError;

    fn deserialize_any<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported(
            "self-describing decoding (CDR has no type tags)",
        ))
    }

    fn deserialize_bool<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        let offset = self.pos;
        match self.take(1)?[0] {
            0 => visitor.visit_bool(false),
            1 => visitor.visit_bool(true),
            b => Err(DecodeError::InvalidValue(format!(
                "bool at payload offset {offset} is {b}, not 0 or 1"
            ))),
        }
    }

    primitive!(deserialize_i8, visit_i8, i8);
    primitive!(deserialize_u8, visit_u8, u8);
    primitive!(deserialize_i16, visit_i16, i16);
    primitive!(deserialize_u16, visit_u16, u16);
    primitive!(deserialize_i32, visit_i32, i32);
    primitive!(deserialize_u32, visit_u32, u32);
    primitive!(deserialize_i64, visit_i64, i64);
    primitive!(deserialize_u64, visit_u64, u64);
    primitive!(deserialize_f32, visit_f32, f32);
    primitive!(deserialize_f64, visit_f64, f64);

    fn deserialize_char<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("char"))
    }

    fn deserialize_str<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        visitor.visit_borrowed_str(self.string()?)
    }

    fn deserialize_string<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        visitor.visit_borrowed_str(self.string()?)
    }

    fn deserialize_bytes<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        let (len, _) = self.length(self.limits.max_sequence_len)?;
        visitor.visit_borrowed_bytes(self.take(len)?)
    }

    fn deserialize_byte_buf<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        self.deserialize_bytes(visitor)
    }

    fn deserialize_option<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("Option"))
    }

    fn deserialize_unit<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("unit"))
    }

    fn deserialize_unit_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _visitor: V,
    ) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("unit struct"))
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_seq<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DecodeError> {
        let (len, _) = self.length(self.limits.max_sequence_len)?;
        visitor.visit_seq(Elements {
            de: self,
            left: len,
        })
    }

    fn deserialize_tuple<V: Visitor<'de>>(
        self,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_seq(Elements {
            de: self,
            left: len,
        })
    }

    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        len: usize,
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_seq(Elements {
            de: self,
            left: len,
        })
    }

    fn deserialize_map<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("map"))
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DecodeError> {
        visitor.visit_seq(Elements {
            de: self,
            left: fields.len(),
        })
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        _visitor: V,
    ) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("enum (derive it as a wire_enum)"))
    }

    fn deserialize_identifier<V: Visitor<'de>>(self, _visitor: V) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("identifier"))
    }

    fn deserialize_ignored_any<V: Visitor<'de>>(
        self,
        _visitor: V,
    ) -> Result<V::Value, DecodeError> {
        Err(DecodeError::Unsupported("ignored fields"))
    }

    fn is_human_readable(&self) -> bool {
        false
    }
}

/// Sequence, fixed-array and struct elements: `left` more to read.
struct Elements<'a, 'de> {
    de: &'a mut Deserializer<'de>,
    left: usize,
}

impl<'de> SeqAccess<'de> for Elements<'_, 'de> {
    type Error = DecodeError;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, DecodeError> {
        if self.left == 0 {
            return Ok(None);
        }
        self.left -= 1;
        seed.deserialize(&mut *self.de).map(Some)
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.left)
    }
}
