//! The one font pacer draws text with (DejaVu Sans, shipped in `assets/fonts` with its
//! licence), embedded so pictures render the same on every machine without system fonts.

/// DejaVu Sans, TrueType.
pub const DEJAVU_SANS: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
