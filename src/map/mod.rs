//! The packed map format (filled in by the map format work).
