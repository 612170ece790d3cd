//! PNG overlays (work in progress).
