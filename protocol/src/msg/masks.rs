//! `vca_msgs/msg/Masks`: the tracker's instance masks for one frame, one entry per class.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{Message, MsgDef, check};
use crate::msg::Header;
use crate::rle;

/// One class's mask on one frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassMask {
    /// Class, `0..MAX_CLASSES`.
    pub class_id: u8,
    /// `false` when the class has no object on this frame (never prompted, reset, occluded or
    /// lost); the mask is then empty.
    pub present: bool,
    /// Object score in [0, 1] (sigmoid of the tracker's object-score logit).
    pub score: f32,
    /// Run-length encoded mask at the frame's size ([`crate::rle`] documents the format).
    pub rle: Vec<u32>,
}

impl ClassMask {
    /// Definition of `vca_msgs/msg/ClassMask`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/ClassMask",
        text: "uint8 class_id\n\
               # false: no object on this frame (never prompted, reset, occluded, lost)\n\
               bool present\n\
               # object score [0,1]\n\
               float32 score\n\
               # row-major run lengths, alternating background/object, starting with background;\n\
               # they sum to width * height\n\
               uint32[] rle\n",
        deps: &[],
    };
}

/// The tracker's masks for one frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Masks {
    /// `stamp`: the stamp of the frame the masks were computed on; `frame_id`: camera name.
    pub header: Header,
    /// Frame rows, pixels.
    pub height: u32,
    /// Frame columns, pixels.
    pub width: u32,
    /// Time from the frame's arrival at the tracker to the masks' publication, µs.
    pub tracker_latency_us: u32,
    /// One entry per class, class ids unique.
    pub classes: Vec<ClassMask>,
}

impl Message for Masks {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/Masks",
        text: "# The tracker's masks for one frame, one entry per class.\n\
               # stamp: the frame's stamp; frame_id: camera name\n\
               std_msgs/Header header\n\
               uint32 height\n\
               uint32 width\n\
               # frame arrival to publication, microseconds\n\
               uint32 tracker_latency_us\n\
               vca_msgs/ClassMask[] classes\n",
        deps: &[Header::DEF, ClassMask::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        let pixels = u64::from(self.width) * u64::from(self.height);
        let mut seen = 0u32;
        for c in &self.classes {
            check::range(
                "Masks.classes.class_id",
                f64::from(c.class_id),
                0.0,
                f64::from(crate::msg::MAX_CLASSES - 1),
            )?;
            if seen & (1 << c.class_id) != 0 {
                return Err(ValidationError::Invalid {
                    field: "Masks.classes.class_id",
                    reason: "duplicate class id",
                });
            }
            seen |= 1 << c.class_id;
            check::range("Masks.classes.score", f64::from(c.score), 0.0, 1.0)?;
            rle::check(&c.rle, pixels)?;
        }
        Ok(())
    }
}
