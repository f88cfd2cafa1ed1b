//! Navigation filter (in progress).
