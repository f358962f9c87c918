//! Aerial worlds: an RGB map and an exact per-pixel label map built from terrain textures.

use image::RgbImage;
use pacer_core::TerrainGroup;
use serde::{Deserialize, Serialize};

/// One label value of a world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LegendEntry {
    /// Label value used in [`World::labels`] and `labels.png`.
    pub index: u16,
    /// Terrain class (campus) or kind (novel) name, e.g. `grass`.
    pub name: String,
    /// Which group the class belongs to.
    pub group: TerrainGroup,
    /// Texture file (relative to the terrain root) used for this label.
    pub texture: String,
}

/// `legend.json`: label index -> terrain, and the world's resolution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Legend {
    /// Metres per pixel.
    pub resolution_m_per_px: f32,
    /// One entry per label value present in the world.
    pub entries: Vec<LegendEntry>,
}

/// An aerial map with exact labels.
///
/// World frame: pixel `(row, col)` covers x in `[col*res, (col+1)*res)` metres and
/// y in `[(H-1-row)*res, (H-row)*res)`: x to the right, y up, origin at the lower-left
/// corner, as Nav2 maps.
#[derive(Debug, Clone)]
pub struct World {
    /// RGB aerial image, `width x height` pixels.
    pub rgb: RgbImage,
    /// Row-major label per pixel (an index into `legend.entries`' `index` values).
    pub labels: Vec<u16>,
    /// What each label means.
    pub legend: Legend,
}
