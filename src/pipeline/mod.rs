//! The localizer pipeline (the paper, section 3): retrieval, matching, temporary poses,
//! semantic scores, and the final weighted RANSAC. This is the only module that sees
//! every other layer.

pub mod config;
pub mod localizer;
pub mod query;
pub mod result;

pub use config::{Capacities, LocalizerConfig, Mode, Pooling, SemanticWeighting};
pub use localizer::{LocalizeError, Localizer, LocalizerError};
pub use query::{Query, QueryError};
pub use result::{CandidateResult, Localization, StageTimings};
