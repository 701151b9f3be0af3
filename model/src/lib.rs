//! # model
//!
//! The one shared, tested model of the vservo cell: the CRS A255 arm (D-H kinematics, Jacobians,
//! analytic inverse kinematics), the pinhole camera and its interaction matrix, the planar
//! homography and scaled reconstruction, the SE(3) workspace metric and SLERP, cubic splines, the
//! collision scene (parry3d) and the scenario file.
//!
//! It owns maths and the scenario type. It must not do I/O beyond reading a scenario, and it knows
//! nothing about IPC or logs.
//!
//! ## Conventions
//! - SI units inside: metres, radians, seconds. Degrees appear only in scenario keys and CLI
//!   flags named `_deg`.
//! - Poses are `Isometry3<f64>` named `a_T_b`-style in docs: `b_t_c` is the camera pose in the
//!   base frame, mapping camera coordinates to base coordinates.
//! - Camera frame: x right, y down, z along the optical axis (out of the lens). Pixel axes u right,
//!   v down, with **positive** focal lengths `fx`, `fy` (the thesis's Eq. 2.2-2.5 use negative
//!   `alpha_u = -lambda K_u`; Eq. 2.19 and vservo use the positive form).
//! - Twists are `[v; w]` (linear first), as in Eq. 2.18.
//! - Joint angles: `theta_i = sign_i * q_i + offset_i` (D-H angle from joint reading). The
//!   built-in `crs-a255` uses sign 1 and offset 0: at `q = 0` the upper arm and forearm point
//!   horizontally along base +x and the camera looks straight down (see [`robot`]).

// `!(x > y)` is how this crate rejects NaN along with out-of-range values; keep the idiom.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod camera;
pub mod error;
pub mod homography;
pub mod linalg;
pub mod motion;
pub mod reference;
pub mod robot;
pub mod scenario;
pub mod scene;
pub mod se3;
pub mod spline;
pub mod text;

pub use camera::{Camera, Intrinsics};
pub use error::ModelError;
pub use reference::Reference;
pub use robot::{Branch, IkSolution, Robot};
pub use scenario::Scenario;
pub use scene::Scene;

/// A joint-space vector of the 5-DOF arm (rad, rad/s, ...).
pub type Vec5 = nalgebra::SVector<f64, 5>;
/// The 6x5 geometric Jacobian.
pub type Jacobian = nalgebra::Matrix6x5<f64>;
/// A twist `[v; w]`.
pub type Twist = nalgebra::Vector6<f64>;
/// Number of joints of the arm.
pub const N_JOINTS: usize = 5;
