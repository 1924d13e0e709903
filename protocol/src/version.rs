//! The protocol version, which travels beside every payload (so that the standard ROS types stay
//! field for field): in the zenoh attachment on the bus, and in MCAP channel metadata under
//! [`MCAP_METADATA_KEY`].
//!
//! The bus attachment ("envelope tag") is: ASCII `vc`, [`PROTOCOL_VERSION`] as a little-endian
//! `u16`, then the payload's full type name in UTF-8 (e.g. `vca_msgs/msg/ActionChunk`), so that a
//! receiver can tell the version and the type before decoding a byte of the payload.

use crate::error::DecodeError;

/// Version of the messages and their semantics this build speaks. Bumped on any change to a
/// `.msg` definition or to the meaning of a field.
///
/// Version notes:
/// - 1: the first set of messages.
/// - 2: `ActionChunk.handover` (`bool`, appended after `inference_time_us`): the policy flags
///   a handover between the arms (additive: every other field keeps its place and meaning).
/// - 3: `Action.handover` (`bool`, appended after `values`): the handover flag of the executed
///   chunk, recorded so that policies learn it (additive as well; a version-2 `Action` is the
///   same bytes without the last one, see [`crate::msg::Action::decode_v2`]).
/// - 4: `OperatorCommand` kinds `HandoverBegin` (12) and `HandoverEnd` (13): the operator
///   labels a teleoperated handover (a version-3 rt-core would refuse them, so the bus says
///   so up front; recordings keep their layout).
/// - 5: `WorkerHealth.queued_classes` (`uint8[]`, appended after `last_error`): the classes
///   waiting in the target queue, for the console (a version-4 receiver would misread the
///   report, so the bus says so up front; episodes' recorded frames, proprio and actions keep
///   their layout).
/// - 6: `Proprio.num_arms` 0: `state` is another robot's state in its own layout (1 to
///   `MAX_OTHER_STATE_DIM` values, no gripper rule), so that a LeRobot dataset of another
///   robot imports as episodes (no byte moves; a version-5 receiver would refuse such a
///   Proprio, so the bus says so up front; recordings keep their layout).
pub const PROTOCOL_VERSION: u16 = 6;

/// Key of the protocol version in MCAP channel metadata (value: the decimal version).
pub const MCAP_METADATA_KEY: &str = "vca_protocol_version";

/// Longest type name an envelope tag may carry.
pub const MAX_TYPE_NAME_LEN: usize = 128;

/// The envelope tag for a payload of type `type_name`.
pub fn tag(type_name: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(4 + type_name.len());
    out.extend_from_slice(b"vc");
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out.extend_from_slice(type_name.as_bytes());
    out
}

/// Checks a received envelope tag and returns the type name it declares:
/// [`DecodeError::MissingVersion`] if it is not a tag, [`DecodeError::UnknownVersion`] if it
/// names another version.
pub fn check_tag(tag: &[u8]) -> Result<&str, DecodeError> {
    let [b'v', b'c', lo, hi, name @ ..] = tag else {
        return Err(DecodeError::MissingVersion);
    };
    let got = u16::from_le_bytes([*lo, *hi]);
    if got != PROTOCOL_VERSION {
        return Err(DecodeError::UnknownVersion {
            got,
            supported: PROTOCOL_VERSION,
        });
    }
    if name.len() > MAX_TYPE_NAME_LEN {
        return Err(DecodeError::MissingVersion);
    }
    std::str::from_utf8(name).map_err(|_| DecodeError::MissingVersion)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags() {
        let t = tag("vca_msgs/msg/Prompt");
        assert_eq!(&t[..4], b"vc\x06\x00");
        assert_eq!(check_tag(&t), Ok("vca_msgs/msg/Prompt"));
        assert_eq!(check_tag(b""), Err(DecodeError::MissingVersion));
        assert_eq!(check_tag(b"vc\x01"), Err(DecodeError::MissingVersion));
        assert_eq!(
            check_tag(b"xx\x01\x00abc"),
            Err(DecodeError::MissingVersion)
        );
        assert_eq!(
            check_tag(b"vc\x06\x00\xff"),
            Err(DecodeError::MissingVersion)
        );
        assert_eq!(
            check_tag(&[b"vc\x06\x00".as_slice(), &[b'a'; 200]].concat()),
            Err(DecodeError::MissingVersion)
        );
        // A version-1 sender (before ActionChunk.handover) is told apart, not misread.
        assert_eq!(
            check_tag(b"vc\x01\x00vca_msgs/msg/ActionChunk"),
            Err(DecodeError::UnknownVersion {
                got: 1,
                supported: PROTOCOL_VERSION
            })
        );
        // A version-3 console (before the handover commands) too.
        assert_eq!(
            check_tag(b"vc\x03\x00vca_msgs/msg/OperatorCommand"),
            Err(DecodeError::UnknownVersion {
                got: 3,
                supported: PROTOCOL_VERSION
            })
        );
        // A version-4 worker (before WorkerHealth.queued_classes) too.
        assert_eq!(
            check_tag(b"vc\x04\x00vca_msgs/msg/WorkerHealth"),
            Err(DecodeError::UnknownVersion {
                got: 4,
                supported: PROTOCOL_VERSION
            })
        );
        // A version-5 rt-core or worker (before Proprio's 0 arms) too.
        assert_eq!(
            check_tag(b"vc\x05\x00vca_msgs/msg/Proprio"),
            Err(DecodeError::UnknownVersion {
                got: 5,
                supported: PROTOCOL_VERSION
            })
        );
        assert_eq!(
            check_tag(b"vc\x09\x00vca_msgs/msg/Prompt"),
            Err(DecodeError::UnknownVersion {
                got: 9,
                supported: PROTOCOL_VERSION
            })
        );
    }
}
