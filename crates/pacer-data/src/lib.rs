//! pacer-data (work in progress).
