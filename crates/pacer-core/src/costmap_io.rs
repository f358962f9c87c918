//! Costmap file formats: PNG heatmap (people), `.npy` (Python), Nav2 YAML + PGM (robots).
//!
//! ## `.npy`
//! A `float32` array of shape `(H, W)`, row 0 on top; masked cells are `NaN`. Reading treats
//! any NaN as masked and any other value as a cost (values outside `[0, 1]` are an error, so a
//! file in another convention is not silently clamped).
//!
//! ## Nav2 `map_server` YAML + PGM
//! Nav2's `scale` mode can mark a cell unknown only through an alpha channel, which PGM does not
//! have. We therefore write `mode: raw`, in which `map_server` loads each pixel value as the
//! occupancy value itself. The value mapping ([`OccupancyScale`], the same for the ROS node's
//! grid) is
//!
//! | pacer | PGM pixel = occupancy value |
//! |---|---|
//! | cost `c` in `[0, 1]` | `round(M c)`, `M` = 98 by default (`--max-value`, 1..=99) |
//! | cost above `X`, only with `--lethal-above X` | 100 (lethal) |
//! | masked / unknown | 255, which `map_server` reads as -1 (unknown) |
//!
//! Why 98 and not 99: since Nav2 PR #5781 costmap_2d's `StaticLayer` reads occupancy **99** as
//! INSCRIBED_INFLATED_OBSTACLE (253) (`inscribed_obstacle_cost_value`, default 99), and 100
//! is lethal on every Nav2. Terrain preference is a cost, not an obstacle, so by default the
//! least preferred terrain is 98, which every Nav2 (`trinary_costmap: false`) reads as a graded
//! cost below inscribed (253) and lethal (254); docs/ROS2.md gives the exact costs.
//!
//! Reading back gives `c = value / M`, within `1 / (2 M)` of the original, and 100 reads as
//! cost 1. `M` is the YAML's `pacer_max_value` key (which `map_server` ignores); a file without
//! it is read with 98, or 99 if it holds a 99 (files of earlier versions wrote `round(99 c)`).
//! The YAML `origin` is the world position of the lower-left corner of the lower-left cell;
//! the PGM's first row is the map's top row (row 0 of [`Costmap`]), which is the image
//! orientation `map_server` expects.
//!
//! costmap_2d's `StaticLayer` keeps the grades only with `trinary_costmap: false`: with Nav2's
//! default `true`, every value below `lethal_cost_threshold` becomes FREE_SPACE and the whole
//! costmap reads as free (docs/ROS2.md has a params file).

use std::path::{Path, PathBuf};

use ndarray::{Array2, ArrayView2};
use ndarray_npy::{ViewNpyExt, WriteNpyExt};
use serde::{Deserialize, Serialize};

use crate::atomic::{atomic_write, atomic_write_set};
use crate::colormap::heatmap_image;
use crate::costmap::Costmap;
use crate::error::{CoreError, Result};
use crate::limits::InputLimits;
use crate::png::{png_bytes, write_png};

/// Pixel value meaning "unknown" in the Nav2 raw-mode PGM.
pub const NAV2_UNKNOWN: u8 = 255;
/// Occupancy value of cost 1 by default: below 99, which Nav2 after PR #5781 reads as
/// inscribed, and 100, lethal.
pub const NAV2_DEFAULT_MAX_VALUE: u8 = 98;
/// The lethal occupancy value, written only under [`OccupancyScale::lethal_above`].
pub const NAV2_LETHAL: u8 = 100;

/// How costs in `[0, 1]` become occupancy values 0..=100 (the PGM export and the ROS node's
/// grids), see the module doc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OccupancyScale {
    max_value: u8,
    lethal_above: Option<f32>,
}

impl Default for OccupancyScale {
    fn default() -> Self {
        OccupancyScale {
            max_value: NAV2_DEFAULT_MAX_VALUE,
            lethal_above: None,
        }
    }
}

impl OccupancyScale {
    /// Cost 1 at `max_value` (1..=99; 99 is inscribed on Nav2 after PR #5781), and, only if
    /// `lethal_above` is given, every cost above it lethal (100). The error is the problem.
    pub fn new(max_value: u8, lethal_above: Option<f32>) -> std::result::Result<Self, String> {
        if !(1..=99).contains(&max_value) {
            return Err(format!(
                "max value {max_value} is not 1..=99 (100 is lethal; use --lethal-above for that)"
            ));
        }
        if let Some(x) = lethal_above {
            if !(0.0..1.0).contains(&x) {
                return Err(format!(
                    "lethal-above cost {x} is not in [0, 1) (no cost is above 1)"
                ));
            }
        }
        Ok(OccupancyScale {
            max_value,
            lethal_above,
        })
    }

    /// The value of cost 1 when not lethal.
    pub fn max_value(&self) -> u8 {
        self.max_value
    }

    /// Costs above this are lethal, if set.
    pub fn lethal_above(&self) -> Option<f32> {
        self.lethal_above
    }

    /// The occupancy value of cost `c` (clamped to `[0, 1]`; NaN reads as 0).
    pub fn value(&self, c: f32) -> u8 {
        let c = if c.is_nan() { 0.0 } else { c.clamp(0.0, 1.0) };
        match self.lethal_above {
            Some(x) if c > x => NAV2_LETHAL,
            _ => (c * f32::from(self.max_value)).round() as u8,
        }
    }

    /// The cost of occupancy value `v`: `v / max` for 0..=max, 1 for lethal, else `None`.
    pub fn cost(&self, v: u8) -> Option<f32> {
        match v {
            NAV2_LETHAL => Some(1.0),
            v if v <= self.max_value => Some(f32::from(v) / f32::from(self.max_value)),
            _ => None,
        }
    }
}

/// The `map_server` YAML we write and read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Nav2MapYaml {
    /// Image file, relative to the YAML file.
    pub image: String,
    /// `raw` (see the module doc for why not `scale`).
    pub mode: String,
    /// Metres per cell.
    pub resolution: f64,
    /// `[x, y, yaw]` of the lower-left corner.
    pub origin: [f64; 3],
    /// Always 0.
    pub negate: u8,
    /// Ignored in raw mode, written for tools that expect it.
    pub occupied_thresh: f64,
    /// Ignored in raw mode, written for tools that expect it.
    pub free_thresh: f64,
    /// The occupancy value of cost 1 ([`OccupancyScale::max_value`]); `map_server` ignores
    /// the key. Absent in files of earlier versions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pacer_max_value: Option<u8>,
}

impl Costmap {
    /// Writes the costmap as a float32 `.npy` (masked cells NaN), atomically.
    pub fn write_npy(&self, path: &Path) -> Result<()> {
        atomic_write(path, &self.npy_bytes()?)
    }

    /// Reads a float32 `(H, W)` `.npy` under the default [`InputLimits`]; NaN cells become
    /// masked.
    pub fn read_npy(path: &Path) -> Result<Costmap> {
        Self::read_npy_limited(path, &InputLimits::default())
    }

    /// Reads a float32 `(H, W)` `.npy`; NaN cells become masked.
    ///
    /// The file is read whole (its size is checked against `limits` first) and viewed in place,
    /// so a header that claims more cells than the file holds is an error, never an allocation
    /// of the claimed size.
    pub fn read_npy_limited(path: &Path, limits: &InputLimits) -> Result<Costmap> {
        // A device (/dev/zero) has no length to check and reads for ever: regular files only.
        let file = crate::limits::open_regular_file(path)?;
        let len = file.metadata().map_err(|e| CoreError::io(path, e))?.len();
        let max_len = 4 * limits.max_cells() + (1 << 16);
        if len > max_len {
            return Err(CoreError::format(
                path,
                format!(
                    "the file is {len} bytes, more than a float32 costmap of {side} x {side} cells (the limit; raise it with --max-image-side)",
                    side = limits.max_side
                ),
            ));
        }
        let mut bytes = Vec::with_capacity(len as usize);
        std::io::Read::read_to_end(&mut std::io::BufReader::new(file), &mut bytes)
            .map_err(|e| CoreError::io(path, e))?;
        Self::from_npy_bytes(&bytes, limits).map_err(|p| CoreError::format(path, p))
    }

    /// Parses the bytes of a float32 `(H, W)` `.npy`; the error is the problem, without a path.
    pub fn from_npy_bytes(
        bytes: &[u8],
        limits: &InputLimits,
    ) -> std::result::Result<Costmap, String> {
        // Viewed in place, the data must be in this machine's byte order; a big-endian file
        // (`>f4`, as NumPy writes on some machines) is swapped into a copy first.
        let swapped = big_endian_f4_as_native(bytes);
        let bytes = swapped.as_deref().unwrap_or(bytes);
        let arr = ArrayView2::<f32>::view_npy(bytes).map_err(|e| {
            format!(
                "not a 2-D float32 .npy array of the size its header says ({e}; the file has {} bytes)",
                bytes.len()
            )
        })?;
        let (h, w) = arr.dim();
        limits
            .dims_problem("costmap", w as u64, h as u64)
            .map_or(Ok(()), Err)?;
        let mut cost = Vec::with_capacity(h * w);
        let mut valid = Vec::with_capacity(h * w);
        for ((r, c), &x) in arr.indexed_iter() {
            if x.is_nan() {
                cost.push(0.0);
                valid.push(false);
            } else if !(0.0..=1.0).contains(&x) {
                return Err(format!("cost {x} at cell ({r}, {c}) is outside [0, 1]"));
            } else {
                cost.push(x);
                valid.push(true);
            }
        }
        Costmap::new(h, w, cost, valid).map_err(|e| e.to_string())
    }

    /// Writes the heatmap PNG (see [`crate::colormap`]), atomically.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_png(&heatmap_image(self), path)
    }

    /// The float32 `.npy` bytes of [`Self::write_npy`].
    pub fn npy_bytes(&self) -> Result<Vec<u8>> {
        let data: Vec<f32> = self
            .costs()
            .iter()
            .zip(self.mask())
            .map(|(&c, &v)| if v { c } else { f32::NAN })
            .collect();
        let arr = Array2::from_shape_vec((self.height(), self.width()), data)
            .map_err(|e| CoreError::Invalid(e.to_string()))?;
        let mut buf = Vec::new();
        arr.write_npy(&mut buf)
            .map_err(|e| CoreError::Invalid(e.to_string()))?;
        Ok(buf)
    }

    /// The `(yaml, pgm)` bytes of [`Self::write_nav2`]; `pgm_name` is what the YAML's `image`
    /// says.
    pub fn nav2_bytes(&self, pgm_name: &str) -> Result<(Vec<u8>, Vec<u8>)> {
        self.nav2_bytes_with(pgm_name, &OccupancyScale::default())
    }

    /// [`Self::nav2_bytes`] with the values of `scale`.
    pub fn nav2_bytes_with(
        &self,
        pgm_name: &str,
        scale: &OccupancyScale,
    ) -> Result<(Vec<u8>, Vec<u8>)> {
        let mut pgm = format!("P5\n{} {}\n255\n", self.width(), self.height()).into_bytes();
        pgm.extend(self.costs().iter().zip(self.mask()).map(|(&c, &v)| {
            if v {
                scale.value(c)
            } else {
                NAV2_UNKNOWN
            }
        }));
        let yaml = Nav2MapYaml {
            image: pgm_name.to_owned(),
            mode: "raw".into(),
            resolution: f32_shortest(self.resolution),
            origin: [self.origin[0], self.origin[1], 0.0],
            negate: 0,
            occupied_thresh: 0.65,
            free_thresh: 0.25,
            pacer_max_value: Some(scale.max_value()),
        };
        let text = serde_yaml::to_string(&yaml).map_err(|e| CoreError::Invalid(e.to_string()))?;
        Ok((text.into_bytes(), pgm))
    }

    /// Writes `NAME.yaml` + `NAME.pgm` for Nav2's `map_server` (see the module doc), as one
    /// set (see [`crate::atomic::atomic_write_set`]). `yaml_path` must end in `.yaml`; the PGM
    /// goes beside it.
    pub fn write_nav2(&self, yaml_path: &Path) -> Result<()> {
        let pgm_path = yaml_path.with_extension("pgm");
        let pgm_name = pgm_path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| CoreError::format(yaml_path, "not a file path"))?;
        let (yaml, pgm) = self.nav2_bytes(&pgm_name)?;
        atomic_write_set(&[(pgm_path, pgm), (yaml_path.to_path_buf(), yaml)])
    }

    /// Writes `DIR/STEM.png`, `.npy`, `.yaml` and `.pgm` (every format pacer exports) as one
    /// set ([`crate::set_dir::write_set_dir`]): a reader sees the four old files or the four
    /// new ones, also when the writer is killed; if any cannot be written, none changes. Returns
    /// the paths written.
    pub fn write_all_formats(&self, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
        self.write_all_formats_with(dir, stem, &OccupancyScale::default())
    }

    /// [`Self::write_all_formats`] with the PGM values of `scale`.
    pub fn write_all_formats_with(
        &self,
        dir: &Path,
        stem: &str,
        scale: &OccupancyScale,
    ) -> Result<Vec<PathBuf>> {
        let png = dir.join(format!("{stem}.png"));
        let npy = dir.join(format!("{stem}.npy"));
        let yaml = dir.join(format!("{stem}.yaml"));
        let pgm = dir.join(format!("{stem}.pgm"));
        let (yaml_bytes, pgm_bytes) = self.nav2_bytes_with(&format!("{stem}.pgm"), scale)?;
        let files = vec![
            (format!("{stem}.png"), png_bytes(&heatmap_image(self))?),
            (format!("{stem}.npy"), self.npy_bytes()?),
            (format!("{stem}.pgm"), pgm_bytes),
            (format!("{stem}.yaml"), yaml_bytes),
        ];
        let members: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
        crate::set_dir::write_set_dir(dir, &members, |staging| {
            crate::set_dir::write_files(staging, &files)
        })?;
        Ok(vec![png, npy, pgm, yaml])
    }

    /// Reads a Nav2 YAML + PGM pair written by [`Costmap::write_nav2`] (raw mode, binary P5),
    /// under the default [`InputLimits`].
    pub fn read_nav2(yaml_path: &Path) -> Result<Costmap> {
        Self::read_nav2_limited(yaml_path, &InputLimits::default())
    }

    /// [`Self::read_nav2`] under explicit limits (the PGM's size is checked before reading).
    pub fn read_nav2_limited(yaml_path: &Path, limits: &InputLimits) -> Result<Costmap> {
        let mut text = String::new();
        std::io::Read::read_to_string(
            &mut std::io::Read::take(crate::limits::open_regular_file(yaml_path)?, 1 << 20),
            &mut text,
        )
        .map_err(|e| CoreError::io(yaml_path, e))?;
        let yaml = parse_nav2_yaml(&text).map_err(|p| CoreError::format(yaml_path, p))?;
        let pgm_path: PathBuf = yaml_path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&yaml.image);
        let pgm_file = crate::limits::open_regular_file(&pgm_path)?;
        let len = pgm_file
            .metadata()
            .map_err(|e| CoreError::io(&pgm_path, e))?
            .len();
        if len > limits.max_cells() + 1024 {
            return Err(CoreError::format(
                &pgm_path,
                format!(
                    "the file is {len} bytes, more than a {side} x {side} PGM (the limit; raise it \
                     with --max-image-side)",
                    side = limits.max_side
                ),
            ));
        }
        let mut bytes = Vec::with_capacity(len as usize);
        std::io::Read::read_to_end(&mut std::io::Read::take(pgm_file, len), &mut bytes)
            .map_err(|e| CoreError::io(&pgm_path, e))?;
        costmap_from_pgm(&bytes, &yaml, limits).map_err(|p| CoreError::format(&pgm_path, p))
    }
}

/// The bytes of a big-endian float32 `.npy` (`'descr': '>f4'`) as the same array in
/// little-endian order, on a little-endian machine; `None` for any other file (left to the
/// reader to accept or refuse).
fn big_endian_f4_as_native(bytes: &[u8]) -> Option<Vec<u8>> {
    if cfg!(target_endian = "big") || bytes.len() < 12 || &bytes[..6] != b"\x93NUMPY" {
        return None;
    }
    let (len, start): (usize, usize) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return None,
    };
    let end = start.checked_add(len).filter(|&e| e <= bytes.len())?;
    let header = std::str::from_utf8(&bytes[start..end]).ok()?;
    let at = header.find("'>f4'")?;
    let mut out = bytes.to_vec();
    out[start + at + 1] = b'<';
    for v in out[end..].chunks_exact_mut(4) {
        v.reverse();
    }
    Some(out)
}

/// Parses and checks a map YAML: mode `raw`, a positive finite resolution, a finite origin.
pub fn parse_nav2_yaml(text: &str) -> std::result::Result<Nav2MapYaml, String> {
    let yaml: Nav2MapYaml = serde_yaml::from_str(text).map_err(|e| format!("bad map YAML: {e}"))?;
    if yaml.mode != "raw" {
        return Err(format!("mode `{}` is not supported, only `raw`", yaml.mode));
    }
    if !(yaml.resolution.is_finite() && yaml.resolution > 0.0) {
        return Err(format!(
            "resolution {} is not a positive number of metres per cell",
            yaml.resolution
        ));
    }
    if !yaml.origin.iter().all(|x| x.is_finite()) {
        return Err(format!("origin {:?} is not finite", yaml.origin));
    }
    Ok(yaml)
}

/// The costmap of a raw-mode PGM described by `yaml` (see the module doc for the values).
pub fn costmap_from_pgm(
    bytes: &[u8],
    yaml: &Nav2MapYaml,
    limits: &InputLimits,
) -> std::result::Result<Costmap, String> {
    let (w, h, pixels) = parse_pgm(bytes, limits)?;
    let max = match yaml.pacer_max_value {
        Some(m) => m,
        // Earlier versions wrote round(99 c) without the key.
        None if pixels.contains(&99) => 99,
        None => NAV2_DEFAULT_MAX_VALUE,
    };
    let scale =
        OccupancyScale::new(max, None).map_err(|e| format!("pacer_max_value in the YAML: {e}"))?;
    let mut cost = Vec::with_capacity(w * h);
    let mut valid = Vec::with_capacity(w * h);
    for &p in pixels {
        if p == NAV2_UNKNOWN {
            cost.push(0.0);
            valid.push(false);
        } else if let Some(c) = scale.cost(p) {
            cost.push(c);
            valid.push(true);
        } else {
            return Err(format!(
                "pixel value {p} is neither 0..={max} (the map's max value), 100 (lethal) nor 255 (unknown)"
            ));
        }
    }
    Ok(Costmap::new(h, w, cost, valid)
        .map_err(|e| e.to_string())?
        .with_geometry(yaml.resolution as f32, [yaml.origin[0], yaml.origin[1]]))
}

/// The f64 whose shortest decimal form is `x`'s: 0.05f32 is 0.05, not the 0.05000000074505806
/// that `f64::from` gives, which is the f32's exact binary value printed in full.
pub fn f32_shortest(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

/// Parses a binary (P5) 8-bit PGM: returns (width, height, pixels).
fn parse_pgm<'a>(
    bytes: &'a [u8],
    limits: &InputLimits,
) -> std::result::Result<(usize, usize, &'a [u8]), String> {
    let mut pos = 0;
    let mut fields = Vec::new();
    while fields.len() < 4 {
        while pos < bytes.len() && (bytes[pos].is_ascii_whitespace() || bytes[pos] == b'#') {
            if bytes[pos] == b'#' {
                while pos < bytes.len() && bytes[pos] != b'\n' {
                    pos += 1;
                }
            } else {
                pos += 1;
            }
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err("truncated PGM header".into());
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    pos += 1; // the single whitespace byte after maxval
    if fields[0] != "P5" {
        return Err(format!(
            "not a binary PGM (magic `{}`, expected P5)",
            fields[0]
        ));
    }
    let num = |s: &str| {
        s.parse::<usize>()
            .map_err(|_| format!("bad PGM header field `{s}`"))
    };
    let (w, h, maxval) = (num(&fields[1])?, num(&fields[2])?, num(&fields[3])?);
    if maxval != 255 {
        return Err(format!("PGM maxval {maxval} is not 255"));
    }
    limits
        .dims_problem("PGM", w as u64, h as u64)
        .map_or(Ok(()), Err)?;
    let pixels = w
        .checked_mul(h)
        .and_then(|n| bytes.get(pos..pos.checked_add(n)?))
        .ok_or_else(|| format!("PGM holds fewer than {w} x {h} pixels (width x height)"))?;
    Ok((w, h, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample_map() -> Costmap {
        let cost: Vec<f32> = (0..12).map(|i| i as f32 / 11.0).collect();
        let mut valid = vec![true; 12];
        valid[5] = false;
        Costmap::new(3, 4, cost, valid)
            .unwrap()
            .with_geometry(0.1, [2.0, -3.5])
    }

    #[test]
    fn npy_round_trip_is_exact_and_keeps_mask() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.npy");
        let m = sample_map();
        m.write_npy(&p).unwrap();
        let r = Costmap::read_npy(&p).unwrap();
        assert_eq!(r.costs(), m.costs());
        assert_eq!(r.mask(), m.mask());
    }

    /// A big-endian `>f4` file, as NumPy writes with `dtype='>f4'`: the header says `>f4` and
    /// each value's bytes are reversed. Read as the same costs and mask.
    #[test]
    fn a_big_endian_npy_is_read_as_the_same_costmap() {
        let m = sample_map();
        let le = m.npy_bytes().unwrap();
        let text_end = 10 + usize::from(u16::from_le_bytes([le[8], le[9]]));
        let header = std::str::from_utf8(&le[10..text_end]).unwrap();
        assert!(header.contains("'<f4'"), "{header}");
        let mut be = le[..10].to_vec();
        be.extend(header.replace("'<f4'", "'>f4'").bytes());
        for v in le[text_end..].chunks_exact(4) {
            be.extend(v.iter().rev());
        }
        let r = Costmap::from_npy_bytes(&be, &InputLimits::default()).unwrap();
        assert_eq!(r.costs(), m.costs());
        assert_eq!(r.mask(), m.mask());
        // A header whose type is neither is still refused.
        let mut other = be.clone();
        let at = be.windows(5).position(|w| w == b"'>f4'").unwrap();
        other[at + 3] = b'8';
        assert!(Costmap::from_npy_bytes(&other, &InputLimits::default()).is_err());
    }

    #[test]
    fn npy_rejects_out_of_range_and_names_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.npy");
        let arr = Array2::<f32>::from_elem((2, 2), 3.0);
        arr.write_npy(std::fs::File::create(&p).unwrap()).unwrap();
        let e = Costmap::read_npy(&p).unwrap_err().to_string();
        assert!(e.contains("bad.npy") && e.contains("outside [0, 1]"), "{e}");
        std::fs::write(&p, b"garbage").unwrap();
        assert!(Costmap::read_npy(&p)
            .unwrap_err()
            .to_string()
            .contains("bad.npy"));
    }

    #[test]
    fn nav2_round_trip_within_quantisation() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("map.yaml");
        let m = sample_map();
        m.write_nav2(&p).unwrap();
        let r = Costmap::read_nav2(&p).unwrap();
        assert_eq!(r.mask(), m.mask());
        for (a, b) in r.costs().iter().zip(m.costs()) {
            assert!((a - b).abs() <= 0.5 / 98.0 + 1e-6, "{a} vs {b}");
        }
        assert_eq!(r.origin, [2.0, -3.5]);
        assert!((r.resolution - 0.1).abs() < 1e-9);
        let yaml = std::fs::read_to_string(&p).unwrap();
        assert!(
            yaml.contains("image: map.pgm")
                && yaml.contains("mode: raw")
                && yaml.contains("pacer_max_value: 98"),
            "{yaml}"
        );
    }

    #[test]
    fn nav2_pgm_values_follow_documented_mapping() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.yaml");
        let m = Costmap::new(
            2,
            2,
            vec![0.0, 1.0, 0.5, 0.3],
            vec![true, true, true, false],
        )
        .unwrap();
        m.write_nav2(&p).unwrap();
        let bytes = std::fs::read(dir.path().join("m.pgm")).unwrap();
        // Header "P5\n2 2\n255\n" then row 0 (top) first: 98 c rounded, masked 255.
        assert_eq!(&bytes[bytes.len() - 4..], &[0, 98, 49, 255]);
        let r = Costmap::read_nav2(&p).unwrap();
        assert_eq!(r.costs()[..3], [0.0, 1.0, 0.5]);

        // Max 60 and lethal above 0.8: 1.0 -> 100 (lethal), 0.5 -> 30, 0.3 -> 18.
        let scale = OccupancyScale::new(60, Some(0.8)).unwrap();
        let m = Costmap::new(2, 2, vec![0.0, 1.0, 0.5, 0.3], vec![true; 4]).unwrap();
        m.write_all_formats_with(dir.path(), "s", &scale).unwrap();
        let bytes = std::fs::read(dir.path().join("s.pgm")).unwrap();
        assert_eq!(&bytes[bytes.len() - 4..], &[0, 100, 30, 18]);
        let r = Costmap::read_nav2(&dir.path().join("s.yaml")).unwrap();
        assert_eq!(r.costs(), &[0.0, 1.0, 0.5, 0.3]);
        assert!(r.mask().iter().all(|&v| v));
    }

    #[test]
    fn pgm_of_earlier_versions_and_bad_values_are_read_right() {
        // No pacer_max_value key and a 99: the earlier round(99 c) scale.
        let yaml = parse_nav2_yaml(
            "image: m.pgm\nmode: raw\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n\
             occupied_thresh: 0.65\nfree_thresh: 0.25\n",
        )
        .unwrap();
        let pgm = |px: &[u8]| {
            let mut b = format!("P5\n{} 1\n255\n", px.len()).into_bytes();
            b.extend_from_slice(px);
            b
        };
        let l = InputLimits::default();
        let m = costmap_from_pgm(&pgm(&[99, 33, 255]), &yaml, &l).unwrap();
        assert_eq!(m.costs()[..2], [1.0, 33.0 / 99.0]);
        let m = costmap_from_pgm(&pgm(&[98, 49]), &yaml, &l).unwrap();
        assert_eq!(m.costs(), &[1.0, 0.5]);
        let with_max = Nav2MapYaml {
            pacer_max_value: Some(50),
            ..yaml.clone()
        };
        let e = costmap_from_pgm(&pgm(&[51]), &with_max, &l).unwrap_err();
        assert!(e.contains("pixel value 51") && e.contains("0..=50"), "{e}");
        let bad = Nav2MapYaml {
            pacer_max_value: Some(0),
            ..yaml
        };
        assert!(costmap_from_pgm(&pgm(&[0]), &bad, &l)
            .unwrap_err()
            .contains("pacer_max_value"));
        assert!(OccupancyScale::new(100, None).is_err());
        assert!(OccupancyScale::new(98, Some(1.0)).is_err());
        assert!(OccupancyScale::new(98, Some(f32::NAN)).is_err());
    }

    /// The default scale never writes 99 (inscribed after Nav2 PR #5781) or 100 (lethal): a
    /// sweep of every millionth of [0, 1], the floats around 1 and the edges, and any f32 at
    /// all in the property below. (The value is monotone in the cost, so the sweep's top is
    /// the maximum.)
    #[test]
    fn the_default_scale_never_writes_inscribed_or_lethal() {
        let s = OccupancyScale::default();
        let mut top = 0;
        for i in 0..=1_000_000u32 {
            let v = s.value(i as f32 / 1e6);
            assert!(v >= top, "monotone at {i}");
            top = v;
        }
        assert_eq!(top, 98);
        let mut c = 1.0f32;
        for _ in 0..1000 {
            c = f32::from_bits(c.to_bits() - 1);
            assert!(s.value(c) <= 98);
        }
        for c in [
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -1.0,
            2.0,
            f32::MAX,
        ] {
            assert!(s.value(c) <= 98, "{c}");
        }
    }

    #[test]
    fn png_heatmap_has_map_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.png");
        sample_map().write_png(&p).unwrap();
        let img = image::open(&p).unwrap();
        assert_eq!((img.width(), img.height()), (4, 3));
    }

    proptest! {
        #[test]
        fn occupancy_mapping_round_trips(c in 0.0f32..=1.0, max in 1u8..=99) {
            let s = OccupancyScale::new(max, None).unwrap();
            let back = s.cost(s.value(c)).unwrap();
            prop_assert!((back - c).abs() <= 0.5 / f32::from(max) + 1e-6);
        }

        #[test]
        fn no_f32_is_inscribed_or_lethal_by_default(bits in any::<u32>()) {
            prop_assert!(OccupancyScale::default().value(f32::from_bits(bits)) <= 98);
        }
    }
}
