//! Semantics: Cityscapes classes, the paper's visibility test (Eq. 1) and the semantic
//! consistency score of a pose against a query label image.

pub mod classes;
pub mod score;
pub mod visibility;

pub use score::{LabelView, SemanticScore, score_pose, visit_visible_points};
pub use visibility::{VisibilityStats, passes_eq1};
