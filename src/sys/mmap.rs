//! Memory mapping of map files.
