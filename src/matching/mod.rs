//! Local descriptor matching (filled in by the matching work).
