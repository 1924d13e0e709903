//! The protocol version, which travels beside every payload (so that the standard ROS types stay
//! field for field): in the zenoh attachment on the bus, and in MCAP channel metadata under
//! [`MCAP_METADATA_KEY`].

use crate::error::DecodeError;

/// Version of the messages and their semantics this build speaks. Bumped on any change to a
/// `.msg` definition or to the meaning of a field.
pub const PROTOCOL_VERSION: u16 = 1;

/// Key of the protocol version in MCAP channel metadata (value: the decimal version).
pub const MCAP_METADATA_KEY: &str = "vca_protocol_version";

/// Length of [`tag`].
pub const TAG_LEN: usize = 4;

/// The version tag sent beside each payload: ASCII `vc`, then [`PROTOCOL_VERSION`] as a
/// little-endian `u16`.
pub fn tag() -> [u8; TAG_LEN] {
    let v = PROTOCOL_VERSION.to_le_bytes();
    [b'v', b'c', v[0], v[1]]
}

/// Checks a received tag: [`DecodeError::MissingVersion`] if it is not one,
/// [`DecodeError::UnknownVersion`] if it names another version.
pub fn check_tag(tag: &[u8]) -> Result<(), DecodeError> {
    match tag {
        [b'v', b'c', lo, hi] => {
            let got = u16::from_le_bytes([*lo, *hi]);
            if got == PROTOCOL_VERSION {
                Ok(())
            } else {
                Err(DecodeError::UnknownVersion {
                    got,
                    supported: PROTOCOL_VERSION,
                })
            }
        }
        _ => Err(DecodeError::MissingVersion),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags() {
        assert_eq!(check_tag(&tag()), Ok(()));
        assert_eq!(check_tag(b""), Err(DecodeError::MissingVersion));
        assert_eq!(check_tag(b"xx\x01\x00"), Err(DecodeError::MissingVersion));
        assert_eq!(check_tag(b"vc\x01\x00\x00"), Err(DecodeError::MissingVersion));
        assert_eq!(
            check_tag(b"vc\x09\x00"),
            Err(DecodeError::UnknownVersion {
                got: 9,
                supported: PROTOCOL_VERSION
            })
        );
    }
}
