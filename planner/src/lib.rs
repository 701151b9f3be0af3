//! # planner
//!
//! The PRM visual path planner of vservo (thesis Ch. 3): a probabilistic roadmap of the arm's
//! collision-free configurations ([`roadmap`], Algorithm 1, with the exact edge check of
//! [`local`]), stored in a versioned, checksummed file ([`file`]), and queried from two images
//! ([`query`], Algorithms 3-5) under visibility, occlusion, collision and joint-limit constraints;
//! the path is then smoothed, re-sampled, timed and splined into a [`model::Reference`]
//! ([`post`], Sec. 3.7).
//!
//! The planner sees only what the thesis's planner sees: pixels of the initial and desired
//! images, the initial configuration, the estimated intrinsics and `d^*`, the robot and the
//! obstacles. It never reads the target's true corners ([`inputs`] renders the images for the
//! command line and the tests, outside the query).
//!
//! See README.md for what this crate owns and must not do.

// `!(x > 0.0)` is deliberate throughout: it is true for NaN, which must fail a check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod calibrate;
pub mod checker;
pub mod file;
pub mod ik;
pub mod inputs;
pub mod local;
pub mod plan;
pub mod post;
pub mod query;
pub mod roadmap;
pub mod route;
pub mod search;
pub mod smoothness;
pub mod topp;
pub mod uncertainty;
pub mod view;

pub use file::RoadmapFileError;
pub use inputs::InputError;
pub use plan::{FailureKind, Plan, PlanError, PlanReport, QueryInput, SearchStats};
pub use post::TimingOptions;
pub use query::Planner;
pub use roadmap::{
    build, BuildStats, PlannerError, Progress, Roadmap, RoadmapKey, RoadmapParams, Stage,
};
