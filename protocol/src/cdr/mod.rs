//! The wire codec: CDR little-endian with the 4-byte encapsulation header, byte for byte what
//! ROS 2 (Fast DDS, Cyclone DDS) writes for the same `.msg` definitions, so recordings and
//! zenoh-bridged topics open in Foxglove and ROS 2 tools.
//!
//! Layout of an encoded message: `00 01 00 00` (CDR_LE, options 0), then the fields in
//! declaration order, each primitive aligned to its size (8 at most) relative to the first byte
//! after the header. See [`ser`] for the full mapping.

mod de;
mod ser;

pub use de::DecodeLimits;

use serde::{Serialize, de::DeserializeOwned};

use crate::error::{DecodeError, EncodeError};

/// Encapsulation header of little-endian plain CDR: representation id `0x0001`, options `0`.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends the CDR encoding of `value`, header included, to `out` (which may already hold bytes;
/// alignment is relative to the payload start). Performs no validation: see
/// [`crate::encode`] for the checked entry point.
pub fn to_writer<T: Serialize + ?Sized>(value: &T, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    out.extend_from_slice(&CDR_LE_HEADER);
    value.serialize(&mut ser::Serializer::new(out))
}

/// The CDR encoding of `value`, header included, without validation.
pub fn to_vec<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::new();
    to_writer(value, &mut out)?;
    Ok(out)
}

/// Decodes a whole buffer (header included) into `T`, without validation: see
/// [`crate::decode`] for the checked entry point. Up to 3 trailing zero bytes (alignment padding
/// some DDS implementations add) are accepted; anything more is [`DecodeError::TrailingBytes`].
pub fn from_slice<T: DeserializeOwned>(
    bytes: &[u8],
    limits: DecodeLimits,
) -> Result<T, DecodeError> {
    let Some((header, payload)) = bytes.split_first_chunk::<4>() else {
        return Err(DecodeError::MissingHeader(bytes.len()));
    };
    let representation = u16::from_be_bytes([header[0], header[1]]);
    if representation != 0x0001 {
        return Err(DecodeError::UnsupportedEncapsulation(representation));
    }
    let mut de = de::Deserializer::new(payload, limits);
    let value = T::deserialize(&mut de)?;
    let rest = de.remaining();
    if rest.len() > 3 || rest.iter().any(|&b| b != 0) {
        return Err(DecodeError::TrailingBytes(rest.len()));
    }
    Ok(value)
}
