//! GPS fault detectors (in progress).
