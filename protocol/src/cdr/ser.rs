//! serde `Serializer` writing little-endian CDR (XCDR1, as ROS 2 uses it).
//!
//! Mapping: `bool`/`u8`/`i8` one byte; 2, 4 and 8-byte primitives aligned to their size relative to
//! the start of the payload (the byte after the encapsulation header); strings as `u32` length
//! including the NUL, the bytes, NUL; sequences (`Vec<T>`) as `u32` element count then elements;
//! byte buffers (`serde_bytes`) as a `uint8[]` sequence copied in one piece; fixed arrays and
//! structs as their elements with no header. Options, maps and data-carrying enums have no CDR
//! encoding and are refused.

use serde::ser::{self, Serialize};

use crate::error::EncodeError;

/// Writes CDR into a growable buffer. `origin` is the index of the first payload byte, against
/// which alignment is computed.
pub(crate) struct Serializer<'a> {
    out: &'a mut Vec<u8>,
    origin: usize,
}

impl<'a> Serializer<'a> {
    /// A serializer appending to `out`, whose payload starts at the current end of `out`.
    pub(crate) fn new(out: &'a mut Vec<u8>) -> Self {
        let origin = out.len();
        Serializer { out, origin }
    }

    fn align(&mut self, n: usize) {
        let pos = self.out.len() - self.origin;
        let pad = (n - pos % n) % n;
        self.out.resize(self.out.len() + pad, 0);
    }

    fn write_len(&mut self, len: usize) -> Result<(), EncodeError> {
        let len = u32::try_from(len).map_err(|_| EncodeError::TooLong(len))?;
        self.align(4);
        self.out.extend_from_slice(&len.to_le_bytes());
        Ok(())
    }
}

macro_rules! primitive {
    ($name:ident, $ty:ty) => {
        fn $name(self, v: $ty) -> Result<(), EncodeError> {
            self.align(std::mem::size_of::<$ty>());
            self.out.extend_from_slice(&v.to_le_bytes());
            Ok(())
        }
    };
}

impl ser::Serializer for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = ser::Impossible<(), EncodeError>;
    type SerializeMap = ser::Impossible<(), EncodeError>;
    type SerializeStruct = Self;
    type SerializeStructVariant = ser::Impossible<(), EncodeError>;

    fn serialize_bool(self, v: bool) -> Result<(), EncodeError> {
        self.out.push(u8::from(v));
        Ok(())
    }
    fn serialize_i8(self, v: i8) -> Result<(), EncodeError> {
        self.out.push(v as u8);
        Ok(())
    }
    fn serialize_u8(self, v: u8) -> Result<(), EncodeError> {
        self.out.push(v);
        Ok(())
    }
    primitive!(serialize_i16, i16);
    primitive!(serialize_u16, u16);
    primitive!(serialize_i32, i32);
    primitive!(serialize_u32, u32);
    primitive!(serialize_i64, i64);
    primitive!(serialize_u64, u64);
    primitive!(serialize_f32, f32);
    primitive!(serialize_f64, f64);

    fn serialize_char(self, _v: char) -> Result<(), EncodeError> {
        Err(EncodeError::Unsupported("char"))
    }
    fn serialize_str(self, v: &str) -> Result<(), EncodeError> {
        self.write_len(v.len() + 1)?;
        self.out.extend_from_slice(v.as_bytes());
        self.out.push(0);
        Ok(())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<(), EncodeError> {
        self.write_len(v.len())?;
        self.out.extend_from_slice(v);
        Ok(())
    }
    fn serialize_none(self) -> Result<(), EncodeError> {
        Err(EncodeError::Unsupported("Option"))
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _v: &T) -> Result<(), EncodeError> {
        Err(EncodeError::Unsupported("Option"))
    }
    fn serialize_unit(self) -> Result<(), EncodeError> {
        Err(EncodeError::Unsupported("unit"))
    }
    fn serialize_unit_struct(self, _name: &'static str) -> Result<(), EncodeError> {
        Err(EncodeError::Unsupported("unit struct"))
    }
    fn serialize_unit_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
    ) -> Result<(), EncodeError> {
        Err(EncodeError::Unsupported("enum (derive it as a wire_enum)"))
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _name: &'static str,
        value: &T,
    ) -> Result<(), EncodeError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _value: &T,
    ) -> Result<(), EncodeError> {
        Err(EncodeError::Unsupported("enum with data"))
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<Self, EncodeError> {
        let len = len.ok_or(EncodeError::Unsupported("sequence of unknown length"))?;
        self.write_len(len)?;
        Ok(self)
    }
    fn serialize_tuple(self, _len: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _name: &'static str, _len: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeTupleVariant, EncodeError> {
        Err(EncodeError::Unsupported("enum with data"))
    }
    fn serialize_map(self, _len: Option<usize>) -> Result<Self::SerializeMap, EncodeError> {
        Err(EncodeError::Unsupported("map"))
    }
    fn serialize_struct(self, _name: &'static str, _len: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeStructVariant, EncodeError> {
        Err(EncodeError::Unsupported("enum with data"))
    }
    fn is_human_readable(&self) -> bool {
        false
    }
}

impl ser::SerializeSeq for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}

impl ser::SerializeTuple for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}

impl ser::SerializeTupleStruct for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}

impl ser::SerializeStruct for &mut Serializer<'_> {
    type Ok = ();
    type Error = EncodeError;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        _key: &'static str,
        value: &T,
    ) -> Result<(), EncodeError> {
        value.serialize(&mut **self)
    }
    fn end(self) -> Result<(), EncodeError> {
        Ok(())
    }
}
