//! The one error type of `pacer-eval`.

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, EvalError>;

/// Evaluation errors.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// From core types and files.
    #[error(transparent)]
    Core(#[from] pacer_core::CoreError),
    /// From the data engine.
    #[error(transparent)]
    Data(#[from] pacer_data::DataError),
    /// From the model.
    #[error(transparent)]
    Model(#[from] pacer_model::ModelError),
    /// From the planner.
    #[error(transparent)]
    Plan(#[from] pacer_plan::PlanError),
    /// From the training crate's validation code (margin ranking error).
    #[error(transparent)]
    Train(#[from] pacer_train::TrainError),
    /// A scenario that cannot be set up.
    #[error("{0}")]
    Scenario(String),
}
