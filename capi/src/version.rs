//! Versions: of the library, and of the ABI the header describes.

use std::ffi::c_char;

/// The ABI version this header describes. It changes whenever a struct's layout, a
/// function's signature or a value's meaning changes; a program must run against the
/// library it was compiled for: check `semloc_abi_version() == SEMLOC_ABI_VERSION` at
/// start-up (`semloc_abi_compatible()` does).
pub const SEMLOC_ABI_VERSION: u32 = 3;

/// The library's version (`"0.1.0"`), a static NUL-terminated string. Thread-safe.
#[unsafe(no_mangle)]
pub extern "C" fn semloc_version() -> *const c_char {
    const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");
    super::boundary::value("semloc_version", c"".as_ptr(), || VERSION.as_ptr().cast::<c_char>())
}

/// The ABI version of the library linked: `SEMLOC_ABI_VERSION` of the header it was built
/// with. Thread-safe.
#[unsafe(no_mangle)]
pub extern "C" fn semloc_abi_version() -> u32 {
    super::boundary::value("semloc_abi_version", 0, || SEMLOC_ABI_VERSION)
}
