//! [`AnyMessage`]: one value of any top-level message type, dispatched by type name (for
//! recorders, replay and tools that handle every topic).

use serde::Serialize;

use crate::cdr::DecodeLimits;
use crate::error::{DecodeError, EncodeError};
use crate::message::{Message, MsgDef, decode, encode};
use crate::msg::*;

macro_rules! any_message {
    ($($ty:ident),+ $(,)?) => {
        /// A message of any of the top-level types that travel on a topic.
        #[derive(Debug, Clone, PartialEq, Serialize)]
        #[serde(untagged)]
        pub enum AnyMessage {
            $(
                #[doc = concat!("A [`", stringify!($ty), "`].")]
                $ty($ty),
            )+
        }

        impl AnyMessage {
            /// Definitions of every top-level type.
            pub const DEFS: &'static [&'static MsgDef] = &[$(<$ty as Message>::DEF),+];

            /// Full ROS 2 type name of the value.
            pub fn type_name(&self) -> &'static str {
                match self {
                    $(AnyMessage::$ty(_) => <$ty as Message>::DEF.name,)+
                }
            }

            /// Decodes `bytes` as the type named `type_name` (and validates it).
            pub fn decode(
                type_name: &str,
                bytes: &[u8],
                limits: DecodeLimits,
            ) -> Result<AnyMessage, DecodeError> {
                $(
                    if type_name == <$ty as Message>::DEF.name {
                        return decode::<$ty>(bytes, limits).map(AnyMessage::$ty);
                    }
                )+
                Err(DecodeError::WrongType {
                    got: type_name.to_owned(),
                    expected: "a vca-rs message type",
                })
            }

            /// Validates and encodes the value.
            pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
                match self {
                    $(AnyMessage::$ty(m) => encode(m),)+
                }
            }
        }

        $(
            impl From<$ty> for AnyMessage {
                fn from(m: $ty) -> AnyMessage {
                    AnyMessage::$ty(m)
                }
            }
        )+
    };
}

any_message!(
    Image,
    CompressedImage,
    JointState,
    Proprio,
    Action,
    ActionChunk,
    Prompt,
    Masks,
    RtStatus,
    OperatorCommand,
    WorkerHealth,
);

/// A camera topic carries either a raw or a compressed frame.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraFrame {
    /// `sensor_msgs/msg/Image`.
    Raw(Image),
    /// `sensor_msgs/msg/CompressedImage`.
    Compressed(CompressedImage),
}

impl CameraFrame {
    /// Decodes a frame of either type, by the type name the sender declared.
    pub fn decode(
        type_name: &str,
        bytes: &[u8],
        limits: DecodeLimits,
    ) -> Result<CameraFrame, DecodeError> {
        if type_name == Image::DEF.name {
            decode(bytes, limits).map(CameraFrame::Raw)
        } else if type_name == CompressedImage::DEF.name {
            decode(bytes, limits).map(CameraFrame::Compressed)
        } else {
            Err(DecodeError::WrongType {
                got: type_name.to_owned(),
                expected: "sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage",
            })
        }
    }

    /// The frame's header.
    pub fn header(&self) -> &Header {
        match self {
            CameraFrame::Raw(i) => &i.header,
            CameraFrame::Compressed(c) => &c.header,
        }
    }
}
