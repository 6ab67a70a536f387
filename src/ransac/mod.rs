//! Weighted LO-RANSAC for absolute pose (filled in by the geometry core).
