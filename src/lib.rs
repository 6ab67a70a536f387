//! semloc: visual localization against a sparse semantic 3D map.
//!
//! An implementation of Shi et al., "Visual Localization Using Sparse Semantic 3D Map"
//! (ICIP 2019), built to run on a vehicle: the map is one memory-mapped file, and a
//! query is localized with fixed-capacity buffers, hard budgets and deterministic results.
//!
//! Layers, bottom up:
//! - [`geometry`]: poses (world-to-camera, COLMAP's `x_cam = R * X + t`), camera models,
//!   the P3P solver and non-linear refinement.
//! - [`ransac`]: weighted LO-RANSAC for absolute pose.
//! - [`map`]: the packed map format: layout, zero-copy reader, writer, verification.
//! - [`retrieval`], [`matching`], [`semantics`]: the stages of the paper.
//! - [`pipeline`]: the [`pipeline::Localizer`] that alone sees all of them.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod geometry;
pub mod map;
pub mod matching;
pub mod pipeline;
pub mod ransac;
pub mod retrieval;
pub mod rng;
pub mod semantics;

// The only module allowed `unsafe`: memory mapping and SIMD kernels, each block with
// its reasoning. Everything else is safe Rust.
#[allow(unsafe_code)]
mod sys;
