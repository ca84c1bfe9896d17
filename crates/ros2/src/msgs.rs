//! The ROS 2 message types Beckon publishes, field for field as their packages define them, so
//! that a robot with the packages installed decodes them: serde structs whose fields are in the
//! `.msg` order (CDR has no field names; order and types are the whole layout).
//!
//! Sources of the definitions:
//! - `hri_msgs` (ROS4HRI), `ros4hri/hri_msgs` at commit `52bdab7f` (the ROS 2 branch):
//!   `IdsList`, `NormalizedRegionOfInterest2D`, `NormalizedPointOfInterest2D`, `Skeleton2D`,
//!   `EngagementLevel`, `Expression`;
//! - `hri_actions_msgs`, `ros4hri/hri_actions_msgs` at commit `02b9d393`: `Intent`;
//! - `std_msgs` / `builtin_interfaces` (ROS 2 core, unchanged since Foxy): `Header`, `Time`,
//!   `String`, `Bool`, `Float32`.

use serde::{Deserialize, Serialize};

/// A ROS 2 message type: its package and name (the DDS type name is
/// `<package>::msg::dds_::<Name>_`).
pub trait RosType {
    /// The package, e.g. `hri_msgs`.
    const PACKAGE: &'static str;
    /// The message's name, e.g. `IdsList`.
    const NAME: &'static str;
}

macro_rules! ros_type {
    ($t:ty, $package:literal, $name:literal) => {
        impl RosType for $t {
            const PACKAGE: &'static str = $package;
            const NAME: &'static str = $name;
        }
    };
}

/// `builtin_interfaces/Time`: seconds and nanoseconds since the Unix epoch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds (`int32`).
    pub sec: i32,
    /// Nanoseconds within the second (`uint32`, < 1e9).
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the Unix epoch; saturates outside what `int32` seconds
    /// hold (before 1970, after 2038).
    pub fn from_unix_ns(ns: i64) -> Self {
        let ns = ns.clamp(0, i64::from(i32::MAX) * 1_000_000_000 + 999_999_999);
        Self { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }

    /// Nanoseconds after the Unix epoch.
    pub fn to_unix_ns(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was captured.
    pub stamp: Time,
    /// The coordinate frame the data is in.
    pub frame_id: String,
}

/// `hri_msgs/IdsList`: the ids of what is tracked now.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdsList {
    /// Header.
    pub header: Header,
    /// The ids.
    pub ids: Vec<String>,
}
ros_type!(IdsList, "hri_msgs", "IdsList");

/// `hri_msgs/NormalizedRegionOfInterest2D`: a box in image coordinates divided by the image's
/// size, each in [0, 1].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NormalizedRegionOfInterest2D {
    /// Header.
    pub header: Header,
    /// Left.
    pub xmin: f32,
    /// Top.
    pub ymin: f32,
    /// Right.
    pub xmax: f32,
    /// Bottom.
    pub ymax: f32,
    /// Confidence in [0, 1].
    pub c: f32,
}
ros_type!(NormalizedRegionOfInterest2D, "hri_msgs", "NormalizedRegionOfInterest2D");

/// `hri_msgs/NormalizedPointOfInterest2D`: a point in [0, 1]^2 with a confidence.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct NormalizedPointOfInterest2D {
    /// x / image width.
    pub x: f32,
    /// y / image height.
    pub y: f32,
    /// Confidence in [0, 1].
    pub c: f32,
}

/// Points in `Skeleton2D` (a fixed-size array in the `.msg`: no length on the wire).
pub const SKELETON_POINTS: usize = 18;

/// `hri_msgs/Skeleton2D`: 18 points in OpenPose's COCO order (NOSE, NECK, RIGHT_SHOULDER,
/// RIGHT_ELBOW, RIGHT_WRIST, LEFT_SHOULDER, LEFT_ELBOW, LEFT_WRIST, RIGHT_HIP, RIGHT_KNEE,
/// RIGHT_ANKLE, LEFT_HIP, LEFT_KNEE, LEFT_ANKLE, LEFT_EYE, RIGHT_EYE, LEFT_EAR, RIGHT_EAR).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skeleton2D {
    /// Header.
    pub header: Header,
    /// The points.
    pub skeleton: [NormalizedPointOfInterest2D; SKELETON_POINTS],
}
ros_type!(Skeleton2D, "hri_msgs", "Skeleton2D");

/// `hri_msgs/EngagementLevel`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EngagementLevel {
    /// Header.
    pub header: Header,
    /// One of the constants of [`Level`] (`uint8`).
    pub level: u8,
}
ros_type!(EngagementLevel, "hri_msgs", "EngagementLevel");

/// The `EngagementLevel` constants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    /// No information.
    Unknown = 0,
    /// Not engaged.
    Disengaged = 1,
    /// Becoming engaged.
    Engaging = 2,
    /// Engaged.
    Engaged = 3,
    /// Becoming disengaged.
    Disengaging = 4,
}

/// `hri_msgs/Expression`: a categorical facial expression (and valence / arousal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Expression {
    /// Header.
    pub header: Header,
    /// One of the package's expression constants (`neutral`, `angry`, ...).
    pub expression: String,
    /// Valence in [-1, 1].
    pub valence: f32,
    /// Arousal in [-1, 1].
    pub arousal: f32,
    /// Confidence in [0, 1].
    pub confidence: f32,
}
ros_type!(Expression, "hri_msgs", "Expression");

/// `hri_actions_msgs/Intent`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Intent {
    /// The action, e.g. [`ENGAGE_WITH`].
    pub action: String,
    /// A JSON object with the action's thematic roles.
    pub data: String,
    /// Who expressed the intent: a person id.
    pub source: String,
    /// How it was conveyed, e.g. [`MODALITY_MOTION`].
    pub modality: String,
    /// 0 lowest, 128 default, 255 highest.
    pub priority: u8,
    /// Confidence in [0, 1].
    pub confidence: f32,
}
ros_type!(Intent, "hri_actions_msgs", "Intent");

/// `Intent.ENGAGE_WITH`.
pub const ENGAGE_WITH: &str = "__intent_engage_with__";
/// `Intent.MODALITY_MOTION`: gestures and displacement (approaching), what the body shows.
pub const MODALITY_MOTION: &str = "motion";
/// `Intent`'s default priority.
pub const DEFAULT_PRIORITY: u8 = 128;

/// `std_msgs/String`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}
ros_type!(StringMsg, "std_msgs", "String");

/// `std_msgs/Bool`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bool {
    /// The value.
    pub data: bool,
}
ros_type!(Bool, "std_msgs", "Bool");

/// `std_msgs/Float32`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Float32 {
    /// The value.
    pub data: f32,
}
ros_type!(Float32, "std_msgs", "Float32");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_split_into_seconds_and_nanoseconds() {
        assert_eq!(Time::from_unix_ns(1_765_000_000_250_000_001), Time { sec: 1_765_000_000, nanosec: 250_000_001 });
        assert_eq!(Time::from_unix_ns(-5), Time { sec: 0, nanosec: 0 });
        assert_eq!(Time::from_unix_ns(i64::MAX), Time { sec: i32::MAX, nanosec: 999_999_999 });
    }
}
