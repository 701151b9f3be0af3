//! Errors of the model crate.

use thiserror::Error;

/// What can go wrong in the model's maths. Scenario-file errors have their own type
/// ([`crate::scenario::ScenarioError`]) because they carry a file and a key.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// The pose cannot be reached by any branch inside the joint limits.
    #[error("no inverse-kinematics branch inside the joint limits reaches the pose")]
    OutsideLimits,
    /// The optical axis is perpendicular to every plane the arm can put it in, or the camera is on
    /// the base axis with no seed to choose the waist angle: the closest pose is not unique.
    #[error("inverse kinematics is singular here: {0}")]
    Singular(&'static str),
    /// Not enough or degenerate point correspondences.
    #[error("homography: {0}")]
    Homography(String),
    /// Spline input is malformed.
    #[error("spline: {0}")]
    Spline(String),
    /// A robot description the analytic IK does not cover.
    #[error("robot description: {0}")]
    Robot(String),
}
