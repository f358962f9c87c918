//! The error type of `pacer-data`: the world crate's, under this crate's name, so world and
//! example errors are one type and pass through `?` unchanged.

pub use pacer_world::error::{Result, WorldError as DataError};
