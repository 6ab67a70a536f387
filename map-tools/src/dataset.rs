//! The dataset folder convention (in progress).
