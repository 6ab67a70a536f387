//! The panic boundary every exported function body runs in, the thread's last error, and
//! the names of the statuses.
//!
//! [`status`] runs a fallible body: `Ok` becomes `SEMLOC_OK` and clears the thread's last
//! error, an error becomes its status and the last error, a panic becomes `SEMLOC_PANIC`.
//! [`value`] runs a body that returns a value (a version, a name) or nothing (`_free`),
//! giving the neutral value on a panic. Neither allocates unless the body fails with an
//! error that holds allocated data (opening a map) or panics.

use std::any::Any;
use std::cell::RefCell;
use std::ffi::{CStr, c_char};
use std::fmt::{self, Write};
use std::mem::MaybeUninit;
use std::panic::{AssertUnwindSafe, catch_unwind};

use super::error::{Error, Failure, semloc_status};
use super::ffi_ptr;

thread_local! {
    /// The last failure of an exported call on this thread. Constant-initialised: the
    /// first access allocates nothing.
    static LAST_ERROR: RefCell<Option<Failure>> = const { RefCell::new(None) };
}

/// Runs `body` as the exported function `function` that returns a status.
pub fn status(function: &'static str, body: impl FnOnce() -> Result<(), Error>) -> semloc_status {
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        #[cfg(test)]
        testing::maybe_panic(function);
        body()
    }));
    let error = match outcome {
        Ok(Ok(())) => {
            set_last_error(None);
            return semloc_status::SEMLOC_OK;
        }
        Ok(Err(error)) => error,
        Err(payload) => Error::Panic(panic_message(payload.as_ref())),
    };
    let status = error.status();
    set_last_error(Some(Failure { function, error }));
    status
}

/// Runs `body` as the exported function `function` that returns a value: `neutral` if it
/// panics (the panic is then the thread's last error). The last error is otherwise left
/// as it is.
pub fn value<T>(function: &'static str, neutral: T, body: impl FnOnce() -> T) -> T {
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        #[cfg(test)]
        testing::maybe_panic(function);
        body()
    }));
    outcome.unwrap_or_else(|payload| {
        set_last_error(Some(Failure { function, error: Error::Panic(panic_message(payload.as_ref())) }));
        neutral
    })
}

fn panic_message(payload: &(dyn Any + Send)) -> String {
    match (payload.downcast_ref::<&str>(), payload.downcast_ref::<String>()) {
        (Some(s), _) => (*s).to_owned(),
        (None, Some(s)) => s.clone(),
        (None, None) => "a panic without a message".to_owned(),
    }
}

fn set_last_error(failure: Option<Failure>) {
    // `try_with`: during thread teardown the slot may be gone; then there is nobody to
    // tell. `try_borrow_mut`: never re-entered, but a failure here must not panic.
    let _ = LAST_ERROR.try_with(|slot| {
        if let Ok(mut slot) = slot.try_borrow_mut() {
            *slot = failure;
        }
    });
}

/// Writes the message of the calling thread's last failed call into `buf`, NUL-terminated
/// and truncated (at a UTF-8 character boundary) to `len - 1` bytes, and returns the
/// message's full length in bytes without the NUL, as `snprintf` does: a return value of
/// `len` or more means the message was truncated. Returns 0 (and writes `""`) when the
/// last call on this thread succeeded or none failed yet.
///
/// Errors of the runtime (opening the map, setting up the localizer, the query) read
/// exactly as the Rust error prints; the ABI's own errors name the function and the
/// parameter. `buf` may be NULL when `len` is 0 (to ask for the length). Does not
/// allocate and does not change the last error. Thread-safe (each thread has its own).
///
/// # Safety
/// `buf` is NULL or valid for writes of `len` bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn semloc_last_error(buf: *mut c_char, len: usize) -> usize {
    value("semloc_last_error", 0, || {
        let out = ffi_ptr::out_bytes(buf, len).unwrap_or_default();
        LAST_ERROR
            .try_with(|slot| match slot.try_borrow().as_deref() {
                Ok(Some(failure)) => write_truncated(out, failure),
                _ => write_truncated(out, &""),
            })
            .unwrap_or(0)
    })
}

/// The C name of `status` (`"SEMLOC_OK"`, ...), a static NUL-terminated string;
/// `"SEMLOC_UNKNOWN_STATUS"` for a value that is no status (the value is taken as an
/// integer, so any value may be passed). Thread-safe.
#[unsafe(no_mangle)]
pub extern "C" fn semloc_status_name(status: u32) -> *const c_char {
    const UNKNOWN: &CStr = c"SEMLOC_UNKNOWN_STATUS";
    value("semloc_status_name", UNKNOWN.as_ptr(), || {
        semloc_status::from_value(status).map_or(UNKNOWN, semloc_status::c_name).as_ptr()
    })
}

/// Writes `message` into `out` as a truncated, NUL-terminated C string; returns its full
/// length.
pub fn write_truncated(out: &mut [MaybeUninit<u8>], message: &dyn fmt::Display) -> usize {
    let mut counter = Counter(0);
    let _ = write!(counter, "{message}");
    let Some(room) = out.len().checked_sub(1) else { return counter.0 };
    let mut writer = Truncating { out: &mut out[..room], at: 0, full: false };
    let _ = write!(writer, "{message}");
    let end = writer.at;
    out[end].write(0);
    counter.0
}

/// Counts the bytes written.
struct Counter(usize);

impl Write for Counter {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.0 = self.0.saturating_add(s.len());
        Ok(())
    }
}

/// Writes into a fixed buffer up to its end, never splitting a character; once a piece
/// did not fit, nothing more is written (the result is a prefix of the message).
struct Truncating<'a> {
    out: &'a mut [MaybeUninit<u8>],
    at: usize,
    full: bool,
}

impl Write for Truncating<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        if self.full {
            return Ok(());
        }
        let room = self.out.len() - self.at;
        let mut take = s.len().min(room);
        while !s.is_char_boundary(take) {
            take -= 1;
        }
        self.full = take < s.len();
        for (dst, src) in self.out[self.at..self.at + take].iter_mut().zip(s.as_bytes()) {
            dst.write(*src);
        }
        self.at += take;
        Ok(())
    }
}

/// A test-only way to make an exported call panic inside its boundary (compiled into
/// test builds only; the library has no such switch).
#[cfg(test)]
pub mod testing {
    use std::cell::Cell;

    thread_local! {
        static PANIC_NEXT: Cell<bool> = const { Cell::new(false) };
    }

    /// The next exported call on this thread panics inside its boundary.
    pub fn panic_next_call() {
        PANIC_NEXT.with(|p| p.set(true));
    }

    pub(super) fn maybe_panic(function: &'static str) {
        if PANIC_NEXT.with(|p| p.replace(false)) {
            panic!("forced by the test hook in {function}");
        }
    }
}
