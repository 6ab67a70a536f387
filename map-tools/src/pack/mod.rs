//! The semantic map compiler.

pub mod grid;
pub mod pca;
