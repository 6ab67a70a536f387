//! pack (in progress).
