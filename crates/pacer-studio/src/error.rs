//! [`ApiError`]: what a request did wrong (or what failed), as an HTTP status and a one-line
//! JSON message the page shows as it is.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};

/// An API failure: the status says whose fault it is, the message what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The request is malformed or names something impossible (400).
    #[error("{0}")]
    BadRequest(String),
    /// No such session, image or terrain (404).
    #[error("{0}")]
    NotFound(String),
    /// The request is well formed but cannot be answered: a contradictory context, an upload
    /// that is not an image, a start cell outside the map (422).
    #[error("{0}")]
    Unprocessable(String),
    /// A limit of the server was reached (413 for bodies, 429 for counts).
    #[error("{0}")]
    TooLarge(String),
    /// Too many sessions or images at once (429).
    #[error("{0}")]
    TooMany(String),
    /// The server failed (500); the message is logged too.
    #[error("{0}")]
    Internal(String),
}

impl ApiError {
    /// The HTTP status of this error.
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest(_) => StatusCode::BAD_REQUEST,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::Unprocessable(_) => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::TooMany(_) => StatusCode::TOO_MANY_REQUESTS,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() {
            tracing::error!("{self}");
        } else {
            tracing::debug!("{status}: {self}");
        }
        (
            status,
            axum::Json(serde_json::json!({ "error": self.to_string() })),
        )
            .into_response()
    }
}

/// Result of a handler.
pub type ApiResult<T> = std::result::Result<T, ApiError>;
