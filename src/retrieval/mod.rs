//! Global descriptor retrieval (filled in by the matching work).
