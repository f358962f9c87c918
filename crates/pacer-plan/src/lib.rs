//! pacer-plan (work in progress).
