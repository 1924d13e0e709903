//! The [`Message`] trait every wire type implements, its `.msg` definition, and the checked
//! encode/decode entry points.

use std::fmt;

use serde::{Serialize, de::DeserializeOwned};

use crate::cdr::{self, DecodeLimits};
use crate::error::{DecodeError, EncodeError, ValidationError};

/// A ROS 2 message definition: its full type name, its `.msg` text, and the definitions of the
/// non-builtin types its fields use.
#[derive(Debug)]
pub struct MsgDef {
    /// Full ROS 2 type name, e.g. `vca_msgs/msg/ActionChunk`.
    pub name: &'static str,
    /// The `.msg` text, constants and comments included.
    pub text: &'static str,
    /// Definitions of the message types the fields refer to (direct dependencies only).
    pub deps: &'static [&'static MsgDef],
}

impl MsgDef {
    /// The name as `.msg` files and `ros2msg` schemas refer to it: `vca_msgs/ActionChunk`.
    pub fn short_name(&self) -> String {
        self.name.replacen("/msg/", "/", 1)
    }

    /// The `ros2msg` schema text, as MCAP and Foxglove expect it: this definition, then every
    /// dependency (transitively, each once, depth first), each after a line of 80 `=` and a line
    /// `MSG: pkg/Type`.
    pub fn ros2msg_schema(&self) -> String {
        let mut out = String::from(self.text.trim_end());
        out.push('\n');
        let mut seen: Vec<&'static str> = vec![self.name];
        fn visit(def: &MsgDef, seen: &mut Vec<&'static str>, out: &mut String) {
            for dep in def.deps {
                if seen.contains(&dep.name) {
                    continue;
                }
                seen.push(dep.name);
                out.push_str(&"=".repeat(80));
                out.push_str("\nMSG: ");
                out.push_str(&dep.short_name());
                out.push('\n');
                out.push_str(dep.text.trim_end());
                out.push('\n');
                visit(dep, seen, out);
            }
        }
        visit(self, &mut seen, &mut out);
        out
    }

    /// This definition and all it depends on, each once, depth first, this one first.
    pub fn closure(&'static self) -> Vec<&'static MsgDef> {
        let mut out = vec![self];
        let mut i = 0;
        while i < out.len() {
            for dep in out[i].deps {
                if !out.iter().any(|d| d.name == dep.name) {
                    out.push(dep);
                }
            }
            i += 1;
        }
        out
    }
}

/// A message that travels between processes and into recordings.
///
/// Field names and order of the Rust struct are exactly those of [`Message::DEF`]'s `.msg` text,
/// so the serde derive produces the ROS 2 CDR layout.
pub trait Message:
    Serialize + DeserializeOwned + Clone + PartialEq + fmt::Debug + Send + Sync + 'static
{
    /// The ROS 2 definition of this type.
    const DEF: &'static MsgDef;

    /// Checks the invariants the `.msg` comments state (finite values, matching lengths, ranges).
    /// Called on every [`encode`] and [`decode`].
    fn validate(&self) -> Result<(), ValidationError>;
}

/// Validates `msg` and returns its CDR encoding (header included).
pub fn encode<M: Message>(msg: &M) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::new();
    encode_into(msg, &mut out)?;
    Ok(out)
}

/// Validates `msg` and writes its CDR encoding into `out`, replacing what it held (reuses its
/// capacity: no allocation once `out` is large enough).
pub fn encode_into<M: Message>(msg: &M, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    msg.validate()?;
    out.clear();
    cdr::to_writer(msg, out)
}

/// Decodes a CDR buffer (header included) into `M` and validates it.
pub fn decode<M: Message>(bytes: &[u8], limits: DecodeLimits) -> Result<M, DecodeError> {
    let msg: M = cdr::from_slice(bytes, limits)?;
    msg.validate()?;
    Ok(msg)
}

/// Declares a field-less enum that travels as a `uint8` with the given values (ROS 2 has no
/// enums: the `.msg` text declares the same values as `uint8` constants). Decoding an unknown
/// value is a [`DecodeError::InvalidValue`]. One variant carries `#[default]`.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $value ),+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The value for a wire byte, if it names one.
            pub fn from_u8(v: u8) -> Option<Self> {
                match v {
                    $( $value => Some($name::$variant), )+
                    _ => None,
                }
            }

            /// The wire byte.
            pub fn as_u8(self) -> u8 {
                self as u8
            }
        }

        impl serde::Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_u8(*self as u8)
            }
        }

        impl<'de> serde::Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let v = <u8 as serde::Deserialize>::deserialize(d)?;
                Self::from_u8(v).ok_or_else(|| {
                    <D::Error as serde::de::Error>::custom(format_args!(
                        "{} has no value {}",
                        stringify!($name),
                        v
                    ))
                })
            }
        }
    };
}
pub(crate) use wire_enum;

/// Validation helpers shared by the message definitions.
pub(crate) mod check {
    use crate::error::ValidationError;

    /// Every value finite.
    pub(crate) fn finite32(field: &'static str, values: &[f32]) -> Result<(), ValidationError> {
        match values.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(ValidationError::NonFinite { field, index }),
            None => Ok(()),
        }
    }

    /// Every value finite.
    pub(crate) fn finite64(field: &'static str, values: &[f64]) -> Result<(), ValidationError> {
        match values.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(ValidationError::NonFinite { field, index }),
            None => Ok(()),
        }
    }

    /// `value` finite and inside `[min, max]`.
    pub(crate) fn range(
        field: &'static str,
        value: f64,
        min: f64,
        max: f64,
    ) -> Result<(), ValidationError> {
        bounded(field, value, min, max, false)
    }

    /// `value` finite and inside `(0, max]` (a rate or a period).
    pub(crate) fn positive(
        field: &'static str,
        value: f64,
        max: f64,
    ) -> Result<(), ValidationError> {
        bounded(field, value, 0.0, max, true)
    }

    fn bounded(
        field: &'static str,
        value: f64,
        min: f64,
        max: f64,
        min_exclusive: bool,
    ) -> Result<(), ValidationError> {
        if !value.is_finite() {
            return Err(ValidationError::NonFinite { field, index: 0 });
        }
        let below = if min_exclusive {
            value <= min
        } else {
            value < min
        };
        if below || value > max {
            return Err(ValidationError::OutOfRange {
                field,
                value,
                min,
                max,
                min_exclusive,
            });
        }
        Ok(())
    }

    /// `got == expected`.
    pub(crate) fn len(
        field: &'static str,
        expected: usize,
        got: usize,
    ) -> Result<(), ValidationError> {
        if expected != got {
            return Err(ValidationError::DimensionMismatch {
                field,
                expected,
                got,
            });
        }
        Ok(())
    }
}
