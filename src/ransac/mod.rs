//! Weighted LO-RANSAC for absolute pose.
//!
//! - [`sampler`]: Walker/Vose alias table, O(1) weighted draws without allocation;
//! - [`lo_ransac`]: the loop over a small [`Estimator`] contract (MSAC, SPRT, LO, adaptive
//!   termination), testable with any estimator;
//! - [`absolute_pose`]: the P3P glue, [`AbsolutePoseRansac`].

pub mod absolute_pose;
pub mod lo_ransac;
pub mod sampler;

pub use crate::geometry::refine::refine_pose;
pub use absolute_pose::{AbsolutePoseRansac, PoseEstimate, PoseModel};
pub use lo_ransac::{Estimator, RansacError, RansacOptions, RansacStats, RefineStage, StopReason, required_iterations};
pub use sampler::AliasSampler;
