//! The one error type of the world and data crates: `pacer-data` re-exports it as
//! `DataError`, so an error of either crate passes through `?` unchanged.

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, WorldError>;

/// Errors of world synthesis, BEV rendering and the data engine.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// Error from a core type or file format.
    #[error(transparent)]
    Core(#[from] pacer_core::CoreError),
    /// A robot pose whose view leaves the world.
    #[error("pose (x={x:.2} m, y={y:.2} m, yaw={yaw:.2} rad) is outside the world ({width_m:.1} x {height_m:.1} m)")]
    PoseOutsideWorld {
        /// x in metres.
        x: f64,
        /// y in metres.
        y: f64,
        /// yaw in radians.
        yaw: f64,
        /// World width in metres.
        width_m: f64,
        /// World height in metres.
        height_m: f64,
    },
    /// A camera file, camera geometry or warp problem.
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// Inputs that cannot be used (no terrain of a needed kind, bad size...).
    #[error("{0}")]
    Invalid(String),
    /// An ordering over terrains that is malformed or does not fit (empty tier, repeated name,
    /// unknown terrain).
    #[error("ordering: {0}")]
    Ordering(String),
}
