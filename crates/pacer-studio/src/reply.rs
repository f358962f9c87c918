//! The costmap reply in its two encodings: JSON (the costs as an array of numbers, `null` where
//! masked) for small costmaps, and the compact binary one (`"format": "f32"`) the page uses,
//! which a 2048 x 1024 costmap needs: 8 MiB of raw floats instead of some 20 MB of JSON text and
//! a `serde_json::Value` per cell on the way.
//!
//! Binary layout (docs/STUDIO.md, "The costmap reply"): the 4 bytes `PCF1`; a little-endian
//! `u32` n; n bytes of UTF-8 JSON (the JSON reply's object without `costs`, padded with spaces
//! so the floats start at a multiple of 4); then `width * height` little-endian `f32` costs,
//! row-major, NaN where masked.

use axum::http::header;
use axum::response::{IntoResponse, Response};
use pacer_core::Costmap;
use serde::Deserialize;
use serde_json::Value;

use crate::error::{ApiError, ApiResult};

/// The first bytes of a binary costmap reply.
pub const MAGIC: &[u8; 4] = b"PCF1";
/// Content type of a binary costmap reply.
pub const CONTENT_TYPE: &str = "application/x-pacer-costmap";
/// Largest costmap sent as JSON, in cells (1024 x 512: a reply of about 5 MB); larger ones
/// only go out as `f32`.
pub const JSON_MAX_CELLS: usize = 1024 * 512;

/// How the costs of a costmap reply are encoded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CostsFormat {
    /// `"costs": [...]` in the JSON object.
    #[default]
    Json,
    /// The binary layout of this module.
    F32,
}

/// The reply of `header` (the JSON object without costs) and the costs of `map` in `format`.
pub fn costmap_reply(mut header: Value, map: &Costmap, format: CostsFormat) -> ApiResult<Response> {
    match format {
        CostsFormat::Json => {
            let cells = map.costs().len();
            if cells > JSON_MAX_CELLS {
                return Err(ApiError::Unprocessable(format!(
                    "the costmap is {} x {} (width x height), {cells} cells; JSON replies hold at \
                     most {JSON_MAX_CELLS}: ask for \"format\": \"f32\" (docs/STUDIO.md)",
                    map.width(),
                    map.height()
                )));
            }
            let costs: Vec<Option<f32>> = map
                .costs()
                .iter()
                .zip(map.mask())
                .map(|(&c, &v)| v.then_some(c))
                .collect();
            header["costs"] = serde_json::to_value(costs).map_err(internal)?;
            Ok(axum::Json(header).into_response())
        }
        CostsFormat::F32 => {
            let bytes = f32_bytes(&header, map)?;
            Ok(([(header::CONTENT_TYPE, CONTENT_TYPE)], bytes).into_response())
        }
    }
}

fn internal(e: serde_json::Error) -> ApiError {
    ApiError::Internal(format!("costmap reply: {e}"))
}

/// The binary layout of `header` and `map`'s costs.
fn f32_bytes(header: &Value, map: &Costmap) -> ApiResult<Vec<u8>> {
    let mut head = serde_json::to_vec(header).map_err(internal)?;
    while (8 + head.len()) % 4 != 0 {
        head.push(b' ');
    }
    let n = u32::try_from(head.len())
        .map_err(|_| ApiError::Internal("costmap reply: header too long".into()))?;
    let mut out = Vec::with_capacity(8 + head.len() + 4 * map.costs().len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(&head);
    for (&c, &v) in map.costs().iter().zip(map.mask()) {
        out.extend_from_slice(&if v { c } else { f32::NAN }.to_le_bytes());
    }
    Ok(out)
}
