//! Semantics: Cityscapes classes, the paper's visibility test (Eq. 1) and the semantic
//! consistency score of a pose against a query label image.

pub mod classes;
pub mod visibility;

pub use visibility::{VisibilityStats, passes_eq1};
