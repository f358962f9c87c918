//! Where labelled BEV views come from, behind one trait, [`ViewSource`], so that patch banks
//! and training examples are built the same way from rendered worlds and from imported frames.
//!
//! - [`FrameSource`]: a fixed list of labelled BEV frames (imported datasets, hand-made views in
//!   tests). Texture overrides (D_synthetic) paste the new texture into the frame in image
//!   space, as the paper did on its real images.
//! - Rendered worlds implement the trait in `crate::world_source` on top of the BEV renderer.
//!
//! Also owns the seeded per-item RNG derivation ([`derive_rng`]) every parallel generator of
//! this crate uses, so results do not depend on the number of threads.

use std::collections::BTreeMap;

use pacer_core::Texture;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::bev::{BevView, Pose};
use crate::error::{DataError, Result};

/// Identifies one view of a source: which scene (world or frame) and from which pose. Frames
/// ignore the pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewKey {
    /// Scene index, `0..num_scenes()`.
    pub scene: usize,
    /// Robot pose in the scene's world frame.
    pub pose: Pose,
}

/// A source of labelled BEV views: every label value of a scene names a terrain.
pub trait ViewSource: Send + Sync {
    /// Number of scenes (worlds or frames).
    fn num_scenes(&self) -> usize;

    /// Label values that can occur in `scene` with their terrain names. Several labels may
    /// share a name (one class drawn from two textures).
    fn scene_labels(&self, scene: usize) -> Vec<(u16, String)>;

    /// A random view of a random scene.
    fn sample_key(&self, rng: &mut ChaCha8Rng) -> Result<ViewKey>;

    /// Human-readable name of a scene, for patch sources and messages.
    fn scene_name(&self, scene: usize) -> String {
        format!("scene {scene}")
    }

    /// `(width, height)` of every view of this source.
    fn view_size(&self) -> (u32, u32);

    /// The view seen from `key`.
    fn render(&self, key: &ViewKey) -> Result<BevView>;

    /// Labels and validity of the view from `key` without its colours, to decide whether a
    /// view is worth rendering. The default renders it; sources with a cheaper way override.
    fn view_labels(&self, key: &ViewKey) -> Result<(Vec<u16>, Vec<bool>)> {
        let v = self.render(key)?;
        Ok((v.labels, v.valid))
    }

    /// The view seen from `key` with every pixel of the given labels re-textured: the
    /// D_synthetic replacement; `seed` varies how the texture is laid (offset, rotation...).
    /// Labels and validity are those of [`Self::render`].
    fn render_overridden(
        &self,
        key: &ViewKey,
        overrides: &[(u16, &Texture)],
        seed: u64,
    ) -> Result<BevView>;

    /// Every terrain name the source can show, sorted.
    fn terrain_names(&self) -> Vec<String> {
        let mut names: Vec<String> = (0..self.num_scenes())
            .flat_map(|s| self.scene_labels(s).into_iter().map(|(_, n)| n))
            .collect();
        names.sort();
        names.dedup();
        names
    }
}

/// Scene-local lookup from label value to terrain name.
#[derive(Debug, Clone, Default)]
pub struct LabelNames {
    map: BTreeMap<u16, String>,
}

impl LabelNames {
    /// From `(label, name)` entries.
    pub fn new(entries: impl IntoIterator<Item = (u16, String)>) -> Self {
        LabelNames {
            map: entries.into_iter().collect(),
        }
    }

    /// Name of a label.
    pub fn get(&self, label: u16) -> Option<&str> {
        self.map.get(&label).map(String::as_str)
    }

    /// Labels carrying `name`.
    pub fn labels_of<'a>(&'a self, name: &'a str) -> impl Iterator<Item = u16> + 'a {
        self.map
            .iter()
            .filter(move |(_, n)| n.as_str() == name)
            .map(|(&l, _)| l)
    }

    /// All `(label, name)` entries.
    pub fn iter(&self) -> impl Iterator<Item = (u16, &str)> {
        self.map.iter().map(|(&l, n)| (l, n.as_str()))
    }
}

/// A fixed list of labelled BEV frames, each with its own label names.
#[derive(Debug, Clone)]
pub struct FrameSource {
    frames: Vec<(BevView, LabelNames, String)>,
}

impl FrameSource {
    /// Wraps frames `(view, label names, frame name for messages)`; fails if there is none, if
    /// a frame's buffers do not match its image size or if frames differ in size (a model takes
    /// one input size).
    pub fn new(frames: Vec<(BevView, LabelNames, String)>) -> Result<Self> {
        let Some((first, _, first_name)) = frames.first() else {
            return Err(DataError::Invalid(
                "a frame source needs at least one frame".into(),
            ));
        };
        let size = first.rgb.dimensions();
        for (v, _, name) in &frames {
            if v.rgb.dimensions() != size {
                return Err(DataError::Invalid(format!(
                    "frame {name} is {} x {} but frame {first_name} is {} x {} (width x height)",
                    v.rgb.width(),
                    v.rgb.height(),
                    size.0,
                    size.1
                )));
            }
            let n = (v.rgb.width() * v.rgb.height()) as usize;
            if v.valid.len() != n || v.labels.len() != n {
                return Err(DataError::Invalid(format!(
                    "frame {name}: {} x {} (width x height) image but {} mask and {} label entries",
                    v.rgb.width(),
                    v.rgb.height(),
                    v.valid.len(),
                    v.labels.len()
                )));
            }
        }
        Ok(FrameSource { frames })
    }

    /// The frames.
    pub fn frames(&self) -> &[(BevView, LabelNames, String)] {
        &self.frames
    }
}

impl ViewSource for FrameSource {
    fn num_scenes(&self) -> usize {
        self.frames.len()
    }

    fn scene_labels(&self, scene: usize) -> Vec<(u16, String)> {
        self.frames
            .get(scene)
            .map(|(_, names, _)| names.iter().map(|(l, n)| (l, n.to_owned())).collect())
            .unwrap_or_default()
    }

    fn sample_key(&self, rng: &mut ChaCha8Rng) -> Result<ViewKey> {
        Ok(ViewKey {
            scene: rng.random_range(0..self.frames.len()),
            pose: Pose {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
        })
    }

    fn scene_name(&self, scene: usize) -> String {
        self.frames
            .get(scene)
            .map_or_else(|| format!("frame {scene}"), |(_, _, n)| n.clone())
    }

    fn view_size(&self) -> (u32, u32) {
        self.frames
            .first()
            .map_or((0, 0), |(v, _, _)| v.rgb.dimensions())
    }

    fn render(&self, key: &ViewKey) -> Result<BevView> {
        self.frames
            .get(key.scene)
            .map(|(v, _, _)| v.clone())
            .ok_or_else(|| DataError::Invalid(format!("no frame {}", key.scene)))
    }

    fn render_overridden(
        &self,
        key: &ViewKey,
        overrides: &[(u16, &Texture)],
        seed: u64,
    ) -> Result<BevView> {
        let mut view = self.render(key)?;
        paste_textures(&mut view, overrides, seed);
        Ok(view)
    }
}

/// Re-textures, in image space, the valid pixels of each overridden label with its texture
/// tiled over the image, shifted by an offset drawn from `seed` (0 = aligned at the origin).
pub fn paste_textures(view: &mut BevView, overrides: &[(u16, &Texture)], seed: u64) {
    let w = view.rgb.width();
    let off = splitmix64(seed);
    let (ox, oy) = if seed == 0 {
        (0, 0)
    } else {
        ((off & 0xffff) as u32, ((off >> 16) & 0xffff) as u32)
    };
    for (i, (&label, &ok)) in view.labels.iter().zip(&view.valid).enumerate() {
        if !ok {
            continue;
        }
        if let Some((_, tex)) = overrides.iter().find(|(l, _)| *l == label) {
            let (tw, th) = tex.image.dimensions();
            if tw == 0 || th == 0 {
                continue;
            }
            let (x, y) = (i as u32 % w, i as u32 / w);
            let px = *tex.image.get_pixel((x + ox) % tw, (y + oy) % th);
            view.rgb.put_pixel(x, y, px);
        }
    }
}

/// Independent, reproducible RNG for item `index` of a generator identified by `(seed,
/// domain)`: item i gets the same numbers whichever thread makes it and in whatever order.
pub fn derive_rng(seed: u64, domain: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(splitmix64(seed) ^ splitmix64(domain ^ 0x9e37_79b9));
    rng.set_stream(index);
    rng
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Test helper shared by this crate's tests: a `w x h` frame whose label is chosen per pixel by
/// `label_at(x, y)` (`None` = invalid), coloured by a distinct noisy colour per label.
#[cfg(test)]
pub(crate) fn painted_view(w: u32, h: u32, label_at: impl Fn(u32, u32) -> Option<u16>) -> BevView {
    let mut rgb = image::RgbImage::new(w, h);
    let mut valid = Vec::with_capacity((w * h) as usize);
    let mut labels = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            match label_at(x, y) {
                Some(l) => {
                    let base = [
                        (l * 70 % 256) as u8,
                        (l * 130 % 256) as u8,
                        (l * 40 % 256) as u8,
                    ];
                    let n = ((x * 7 + y * 13) % 16) as u8;
                    rgb.put_pixel(
                        x,
                        y,
                        image::Rgb([
                            base[0].saturating_add(n),
                            base[1].saturating_add(n),
                            base[2],
                        ]),
                    );
                    valid.push(true);
                    labels.push(l);
                }
                None => {
                    valid.push(false);
                    labels.push(0);
                }
            }
        }
    }
    BevView { rgb, valid, labels }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_rngs_are_reproducible_and_distinct() {
        let a: u64 = derive_rng(1, 2, 3).random();
        assert_eq!(a, derive_rng(1, 2, 3).random::<u64>());
        assert_ne!(a, derive_rng(1, 2, 4).random::<u64>());
        assert_ne!(a, derive_rng(1, 5, 3).random::<u64>());
        assert_ne!(a, derive_rng(9, 2, 3).random::<u64>());
    }

    #[test]
    fn paste_replaces_only_chosen_valid_labels() {
        let mut v = painted_view(
            4,
            2,
            |x, _| if x == 0 { None } else { Some((x % 2) as u16) },
        );
        let before = v.rgb.clone();
        let tex = Texture {
            file: "novel/x/t.png".into(),
            image: image::RgbImage::from_pixel(2, 2, image::Rgb([1, 2, 3])),
            look: Default::default(),
        };
        paste_textures(&mut v, &[(1, &tex)], 0);
        for y in 0..2 {
            for x in 0..4 {
                let px = *v.rgb.get_pixel(x, y);
                if x % 2 == 1 {
                    assert_eq!(px, image::Rgb([1, 2, 3]));
                } else {
                    assert_eq!(px, *before.get_pixel(x, y));
                }
            }
        }
    }

    #[test]
    fn frame_source_checks_sizes() {
        let a = painted_view(4, 2, |_, _| Some(0));
        let b = painted_view(4, 3, |_, _| Some(0));
        let err = FrameSource::new(vec![
            (a, LabelNames::default(), "a.png".into()),
            (b, LabelNames::default(), "b.png".into()),
        ])
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("b.png is 4 x 3") && err.contains("a.png is 4 x 2"),
            "{err}"
        );
    }

    #[test]
    fn frame_source_checks_buffers() {
        let mut v = painted_view(4, 2, |_, _| Some(0));
        v.labels.pop();
        let err = FrameSource::new(vec![(v, LabelNames::default(), "f.png".into())]).unwrap_err();
        assert!(err.to_string().contains("f.png"), "{err}");
    }
}
