//! The localizer pipeline (the paper, section 3), the only module that sees every other
//! layer. [`Localizer::localize`] runs the paper's stages in order, each a function of its
//! own file:
//!
//! 1. `retrieve`: the top-k database images by global descriptor;
//! 2. `candidates`, per retrieved image: matching lifted to 2D-3D (`match_and_lift`),
//!    a temporary pose (`temporary_pose`) and its semantic score (`semantic_score`, Eq. 1);
//! 3. `pooling`: the scores as normalised weights of the pooled 2D-3D matches;
//! 4. `final_pose`: the final weighted RANSAC and the refinement on its inliers;
//! 5. beyond the paper, [`integrity`]: the pose's evidence, covariance and calibrated
//!    confidence, and whether it is reported.

mod candidates;
pub mod config;
mod final_pose;
pub mod integrity;
pub mod localizer;
mod pooling;
pub mod prior;
pub mod query;
pub mod result;
mod retrieve;

pub use config::{Capacities, LocalizerConfig, Mode, Pooling, SecondModeRetry, SemanticWeighting};
pub use integrity::{ConfidenceModel, Evidence, LogisticModel, RejectReason, SecondMode, Status};
pub use localizer::{Localizer, SetupError};
pub use prior::{Prior, PriorOptions, PriorOutcome};
pub use query::{Query, QueryError};
pub use result::{CandidateResult, Localization, StageTimings};
