//! Domain types shared by every stage of pacer, and their file formats.
//!
//! - [`Costmap`]: an H x W grid of terrain costs in `[0, 1]` with a validity mask, a resolution
//!   (metres per cell) and an origin. Written and read as a PNG heatmap (for people), `.npy`
//!   (for Python) and a Nav2 `map_server` YAML + PGM pair (for robots), see [`costmap_io`].
//! - [`PreferenceContext`]: n >= 1 ordered pairs of RGB terrain patches ("the top patch's terrain
//!   is preferred to the bottom one's"), loaded from a YAML file and packed into the paper's
//!   `(n*3) x 2h x w` tensor layout, see [`context`].
//! - [`TerrainLibrary`]: the `campus/CLASS/*.png` + `novel/KIND/*.png` texture layout of
//!   `data/terrain`, see [`terrain`].
//! - [`atomic_write`]: every file pacer writes goes through a temp file + rename;
//!   [`set_dir::write_set_dir`]: files that belong together are swapped in as one folder.
//! - [`InputLimits`]: how large an input may be; the one image reader that enforces it.
//! - [`write_png`]: the one PNG writer (atomic, `.png` names only).
//! - [`Progress`]: how long library work reports progress; only the binary draws bars.
//!
//! This crate knows nothing about neural networks, planning or world generation: it only owns
//! the types that cross those boundaries and how they are stored.

pub mod atomic;
pub mod colormap;
pub mod context;
pub mod costmap;
pub mod costmap_io;
pub mod error;
#[cfg(feature = "figure")]
pub mod figure;
pub mod font;
pub mod implied;
pub mod limits;
pub mod metrics;
pub mod png;
pub mod progress;
pub mod set_dir;
pub mod terrain;
pub mod terrain_meta;

pub use atomic::{atomic_write, atomic_write_with};
pub use context::{
    crop_patch, find_cycle, patch_identity, ContextFile, Patch, PreferenceContext, PreferencePair,
    DEFAULT_PATCH_SIZE,
};
pub use costmap::{Cell, Costmap};
pub use error::{CoreError, Result};
pub use limits::{InputLimits, MAX_PATCH_SIZE};
pub use png::{check_png_name, png_bytes, write_png};
pub use progress::{no_progress, Progress, ProgressFn};
pub use terrain::{TerrainClass, TerrainGroup, TerrainLibrary, Texture};
pub use terrain_meta::{
    CampusRole, NovelRole, NovelTheme, TerrainEntry, TerrainMeta, TerrainRole, TextureLook,
    TexturePattern, TERRAIN_META_FILE,
};
