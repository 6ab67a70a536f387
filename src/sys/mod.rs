//! The one module where `unsafe` is allowed: memory mapping ([`mmap`]) and the SIMD
//! kernels behind run-time CPU feature detection ([`simd`]). Every block states why it
//! is sound.

pub mod mmap;
pub mod simd;
