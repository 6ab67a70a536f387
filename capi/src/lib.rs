//! The C ABI of semloc: `libsemloc.a`, `libsemloc.so` and `include/semloc.h`.
//!
//! What C sees is declared here in C's spelling (`semloc_map`, `semloc_status`,
//! `SEMLOC_OK`), so the header cbindgen generates names exactly the Rust items. The
//! conventions (the header's opening comment says the same):
//!
//! - **Status.** Every fallible function returns a [`semloc_status`] with a stable value;
//!   [`semloc_last_error`] gives the message of the calling thread's last failed call,
//!   the runtime's errors exactly as they print (`Display`). Functions that cannot fail
//!   (the versions, `_free`) return no status.
//! - **Ownership.** Handles are opaque; each `_open` / `_new` has its `_free`, and freeing
//!   NULL does nothing. A localizer holds its own reference to its map: the map handle may
//!   be freed before the localizers built on it.
//! - **Borrowing.** Every pointer given to a call is borrowed for the duration of that
//!   call only; nothing keeps it afterwards. Pointer + length pairs: NULL with length 0 is
//!   an empty (or absent, for optional inputs) array, NULL with a length is
//!   `SEMLOC_NULL_PARAMETER`; arrays of `float`, `double` and `uint32_t` must be aligned
//!   for their type (`SEMLOC_MISALIGNED_POINTER`).
//! - **Threads.** A map may be used from any number of threads at once; a localizer from
//!   one thread at a time (many localizers over one map may run on several threads).
//! - **Panics.** Every exported body runs inside [`boundary`]: a Rust panic never unwinds
//!   into C, it becomes `SEMLOC_PANIC` (or the function's neutral value).
//!
//! Layout: [`ffi_ptr`] is the one module with `unsafe` (raw pointers to references,
//! slices and boxes); [`boundary`] the panic boundary, the thread's last error and the
//! statuses' names; [`error`] and [`result`] plain types; the other modules one part of
//! the ABI each.
#![warn(missing_docs)]
// The runtime crate's unsafe discipline: every unsafe block has a `SAFETY:` comment and
// does one unsafe thing, every `unsafe fn` documents its contract.
#![deny(clippy::undocumented_unsafe_blocks, clippy::multiple_unsafe_ops_per_block, clippy::missing_safety_doc)]
// The ABI's types carry C's names.
#![allow(non_camel_case_types)]
// Submodules name each other through `super::`, never `crate::`: the tests include these
// sources as a module of their own crate (tests/common/mod.rs).

pub mod boundary;
pub mod config;
pub mod error;
mod ffi_ptr;
pub mod localizer;
pub mod map;
pub mod pose_text;
pub mod query;
pub mod result;
pub mod tracker;
pub mod version;

// The ABI at the crate root. (When the tests include these sources as a module, what they
// do not use of it is an unused import.)
#[allow(unused_imports)]
pub use boundary::{semloc_last_error, semloc_status_name};
#[allow(unused_imports)]
pub use config::{semloc_config, semloc_config_default};
#[allow(unused_imports)]
pub use error::semloc_status;
#[allow(unused_imports)]
pub use localizer::{semloc_localize, semloc_localizer, semloc_localizer_free, semloc_localizer_new};
#[allow(unused_imports)]
pub use map::{semloc_map, semloc_map_free, semloc_map_get_info, semloc_map_info, semloc_map_open};
#[allow(unused_imports)]
pub use pose_text::semloc_format_pose;
#[allow(unused_imports)]
pub use query::{semloc_prior, semloc_query};
#[allow(unused_imports)]
pub use result::{semloc_candidate, semloc_pose, semloc_result};
#[allow(unused_imports)]
pub use tracker::{
    semloc_prior_source, semloc_track, semloc_track_info, semloc_tracker, semloc_tracker_free, semloc_tracker_new,
    semloc_tracker_options, semloc_tracker_options_default, semloc_tracker_reset,
};
#[allow(unused_imports)]
pub use version::{SEMLOC_ABI_VERSION, semloc_abi_version, semloc_version};
