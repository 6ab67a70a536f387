//! Geometry: poses, camera models, minimal and non-minimal pose solvers, refinement.
//!
//! Knows nothing of the map format or the pipeline.

pub mod camera;
pub mod pose;

pub use camera::{Camera, CameraError, CameraModelId};
pub use pose::Pose;
