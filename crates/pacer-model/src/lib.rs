//! pacer-model (work in progress).
