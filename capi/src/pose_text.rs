//! A pose as text, exactly as `map-tools` writes poses files.

use std::ffi::c_char;
use std::fmt;

use super::boundary;
use super::error::{Error, semloc_status};
use super::ffi_ptr;
use super::result::semloc_pose;

/// A buffer of this many bytes holds the text of any pose (`semloc_format_pose`).
pub const SEMLOC_POSE_TEXT_MAX: usize = 2560;

/// A pose's seven numbers as `map-tools` writes them.
struct PoseText<'a>(&'a semloc_pose);

impl fmt::Display for PoseText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let q = self.0.quat_wxyz;
        // The canonical sign, as `Pose::quat_wxyz` gives it (a no-op on the library's poses).
        let s = if q[0] < 0.0 { -1.0 } else { 1.0 };
        let [tx, ty, tz] = self.0.translation;
        write!(f, "{} {} {} {} {tx} {ty} {tz}", s * q[0], s * q[1], s * q[2], s * q[3])
    }
}

/// Writes `pose` as text, `qw qx qy qz tx ty tz` (NUL-terminated, no newline), exactly as
/// `map-tools localize` writes poses files: `qw >= 0`, each number the shortest decimal
/// that reads back to the same double (Rust's formatting: no exponent, `1` for 1.0), so
/// the text compares byte for byte and parses back bit-exactly. `*out_len` (if not NULL)
/// gets the text's length without the NUL. `SEMLOC_INSUFFICIENT_SIZE` when `len` is
/// too short (then `""` is written when `len > 0`; `buf` may be NULL when `len` is 0, to
/// ask for the length); `SEMLOC_POSE_TEXT_MAX` bytes always suffice. Thread-safe; does not
/// allocate.
///
/// # Safety
/// `pose` is NULL or points to a `semloc_pose`; `buf` is NULL or valid for writes of
/// `len` bytes; `out_len` is NULL or valid for a write of a `size_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn semloc_format_pose(
    pose: *const semloc_pose,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> semloc_status {
    boundary::status("semloc_format_pose", || {
        let pose = ffi_ptr::get(pose, "pose")?;
        let out = ffi_ptr::out_bytes(buf, len)?;
        let text = PoseText(pose);
        let needed = boundary::write_truncated(&mut [], &text);
        if !out_len.is_null() {
            ffi_ptr::write(out_len, needed, "out_len")?;
        }
        if needed >= len {
            boundary::write_truncated(out, &"");
            return Err(Error::Short { name: "buf", needed: needed + 1, got: len });
        }
        boundary::write_truncated(out, &text);
        Ok(())
    })
}
