//! `vca_msgs/msg/Prompt`: an operator's click, box or reset for one class.

use serde::{Deserialize, Serialize};

use crate::error::ValidationError;
use crate::message::{Message, MsgDef, check, wire_enum};
use crate::msg::Header;

/// Largest number of tracked classes (class ids are `0..MAX_CLASSES`).
pub const MAX_CLASSES: u8 = 16;

wire_enum! {
    /// What a prompt does.
    pub enum PromptKind {
        /// Positive/negative points for the class ([`Prompt::points`], at least one).
        #[default]
        Points = 0,
        /// A box ([`Prompt::box_xyxy`]), optionally refined by points.
        Box = 1,
        /// Forget the class: its memory becomes the empty-object mask.
        Reset = 2,
    }
}

/// One clicked point, in pixels of the frame the operator saw (origin at the top-left corner of
/// the top-left pixel; the centre of pixel (0, 0) is (0.5, 0.5)).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PromptPoint {
    /// Column coordinate, pixels, in `[0, width]`.
    pub x: f32,
    /// Row coordinate, pixels, in `[0, height]`.
    pub y: f32,
    /// `true`: part of the object (click); `false`: not part of it (shift-click).
    pub positive: bool,
}

impl PromptPoint {
    /// Definition of `vca_msgs/msg/PromptPoint`.
    pub const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/PromptPoint",
        text: "# pixels of the clicked frame; origin at the top-left corner\n\
               float32 x\n\
               float32 y\n\
               # true: object, false: background\n\
               bool positive\n",
        deps: &[],
    };
}

/// A prompt for one class, referring to the frame the operator clicked on.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Prompt {
    /// `stamp`: the stamp of the frame the operator clicked on (not the time of the click);
    /// `frame_id`: the camera's name.
    pub header: Header,
    /// Increasing per console; the worker applies prompts in this order.
    pub seq: u64,
    /// Class, `0..MAX_CLASSES`.
    pub class_id: u8,
    /// What the prompt does.
    pub kind: PromptKind,
    /// Points (for [`PromptKind::Points`] at least one; optional refinement for a box).
    pub points: Vec<PromptPoint>,
    /// For [`PromptKind::Box`]: x0, y0, x1, y1 in pixels with x0 < x1 and y0 < y1; zeros otherwise.
    #[serde(rename = "box")]
    pub box_xyxy: [f32; 4],
}

impl Message for Prompt {
    const DEF: &'static MsgDef = &MsgDef {
        name: "vca_msgs/msg/Prompt",
        text: "# An operator's prompt for one class, on the frame they clicked.\n\
               uint8 KIND_POINTS=0\n\
               uint8 KIND_BOX=1\n\
               uint8 KIND_RESET=2\n\
               # stamp: the clicked frame's stamp; frame_id: camera name\n\
               std_msgs/Header header\n\
               uint64 seq\n\
               # 0..15\n\
               uint8 class_id\n\
               uint8 kind\n\
               vca_msgs/PromptPoint[] points\n\
               # x0 y0 x1 y1, pixels (KIND_BOX)\n\
               float32[4] box\n",
        deps: &[Header::DEF, PromptPoint::DEF],
    };

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check::range(
            "Prompt.class_id",
            f64::from(self.class_id),
            0.0,
            f64::from(MAX_CLASSES - 1),
        )?;
        for p in &self.points {
            check::finite32("Prompt.points", &[p.x, p.y])?;
        }
        check::finite32("Prompt.box", &self.box_xyxy)?;
        match self.kind {
            PromptKind::Points if self.points.is_empty() => Err(ValidationError::Invalid {
                field: "Prompt.points",
                reason: "a points prompt needs at least one point",
            }),
            PromptKind::Box => {
                let [x0, y0, x1, y1] = self.box_xyxy;
                if x0 < x1 && y0 < y1 {
                    Ok(())
                } else {
                    Err(ValidationError::Invalid {
                        field: "Prompt.box",
                        reason: "needs x0 < x1 and y0 < y1",
                    })
                }
            }
            _ => Ok(()),
        }
    }
}
