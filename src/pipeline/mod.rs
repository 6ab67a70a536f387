//! The localizer pipeline (filled in later).
