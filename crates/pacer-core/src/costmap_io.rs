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
//! occupancy value itself. The value mapping is
//!
//! | pacer | PGM pixel = occupancy value |
//! |---|---|
//! | cost `c` in `[0, 1]` | `round(99 c)`, i.e. 0..=99 (the graded range `scale` mode produces) |
//! | masked / unknown | 255, which `map_server` reads as -1 (unknown) |
//!
//! 100 (lethal) is never written: terrain preference is not an obstacle, and costmap_2d's
//! static layer then maps 0..=99 to costs 0..=251, below Nav2's inscribed (253) and lethal
//! (254), so the map merges with obstacle layers as expected. Reading back gives
//! `c = value / 99`, within 1/198 of the original. The YAML `origin` is the world position of
//! the lower-left corner of the lower-left cell; the PGM's first row is the map's top row
//! (row 0 of [`Costmap`]), which is the image orientation `map_server` expects.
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
/// Largest occupancy value we write (cost 1).
pub const NAV2_MAX_OCCUPANCY: u8 = 99;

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
        let mut pgm = format!("P5\n{} {}\n255\n", self.width(), self.height()).into_bytes();
        pgm.extend(self.costs().iter().zip(self.mask()).map(|(&c, &v)| {
            if v {
                cost_to_occupancy(c)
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
        let png = dir.join(format!("{stem}.png"));
        let npy = dir.join(format!("{stem}.npy"));
        let yaml = dir.join(format!("{stem}.yaml"));
        let pgm = dir.join(format!("{stem}.pgm"));
        let (yaml_bytes, pgm_bytes) = self.nav2_bytes(&format!("{stem}.pgm"))?;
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
    let mut cost = Vec::with_capacity(w * h);
    let mut valid = Vec::with_capacity(w * h);
    for &p in pixels {
        match p {
            NAV2_UNKNOWN => {
                cost.push(0.0);
                valid.push(false);
            }
            0..=NAV2_MAX_OCCUPANCY => {
                cost.push(occupancy_to_cost(p));
                valid.push(true);
            }
            other => {
                return Err(format!(
                    "pixel value {other} is neither 0..=99 nor 255 (unknown)"
                ))
            }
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

/// Cost in `[0, 1]` to the occupancy value 0..=99 written to the PGM.
pub fn cost_to_occupancy(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * f32::from(NAV2_MAX_OCCUPANCY)).round() as u8
}

/// Occupancy value 0..=99 back to a cost.
pub fn occupancy_to_cost(o: u8) -> f32 {
    f32::from(o.min(NAV2_MAX_OCCUPANCY)) / f32::from(NAV2_MAX_OCCUPANCY)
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
            assert!((a - b).abs() <= 0.5 / 99.0 + 1e-6, "{a} vs {b}");
        }
        assert_eq!(r.origin, [2.0, -3.5]);
        assert!((r.resolution - 0.1).abs() < 1e-9);
        let yaml = std::fs::read_to_string(&p).unwrap();
        assert!(
            yaml.contains("image: map.pgm") && yaml.contains("mode: raw"),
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
        // Header "P5\n2 2\n255\n" then row 0 (top) first.
        assert_eq!(&bytes[bytes.len() - 4..], &[0, 99, 50, 255]);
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
        fn occupancy_mapping_round_trips(c in 0.0f32..=1.0) {
            let back = occupancy_to_cost(cost_to_occupancy(c));
            prop_assert!((back - c).abs() <= 0.5 / 99.0 + 1e-6);
        }
    }
}
