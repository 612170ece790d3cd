//! Synthetic BOP scenes (work in progress).
