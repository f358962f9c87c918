//! pacer-eval (work in progress).
