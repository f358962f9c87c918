//! pacer-train (work in progress).
