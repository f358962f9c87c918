//! Small deterministic hashing and value-noise helpers shared by layout and texturing.
//!
//! Everything here is a pure function of integers and `f64` arithmetic (no platform hasher, no
//! global state), so worlds are reproducible bit for bit on one machine and, barring libm
//! differences in `sin`/`cos`, across machines.

/// `x.floor()` without a libm call (x86-64 without SSE4.1 has no floor instruction); exact for
/// |x| < 2^31.
#[inline]
pub(crate) fn floor_f32(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.floor()` without a libm call; exact for |x| < 2^62.
#[inline]
pub(crate) fn floor_f64(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// SplitMix64 finaliser: a good 64-bit mixing function.
#[inline]
pub(crate) fn mix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Hash of a lattice point and a seed.
#[inline]
pub(crate) fn hash2(ix: i64, iy: i64, seed: u64) -> u64 {
    mix64(seed ^ mix64((ix as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (iy as u64)))
}

/// Hash mapped to `[0, 1)`.
#[inline]
pub(crate) fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Value noise in `[-1, 1]` with smooth (quintic) interpolation, lattice spacing 1.
pub(crate) fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (floor_f64(x), floor_f64(y));
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (x - fx, y - fy);
    let s = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (sx, sy) = (s(tx), s(ty));
    let v = |dx: i64, dy: i64| unit(hash2(ix + dx, iy + dy, seed)) * 2.0 - 1.0;
    let a = v(0, 0) + (v(1, 0) - v(0, 0)) * sx;
    let b = v(0, 1) + (v(1, 1) - v(0, 1)) * sx;
    a + (b - a) * sy
}

/// Fractal sum of `octaves` value-noise octaves (gain 0.5, lacunarity 2), roughly in `[-1, 1]`.
pub(crate) fn fbm(x: f64, y: f64, seed: u64, octaves: u32) -> f64 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for o in 0..octaves {
        sum += amp * value_noise(x * freq, y * freq, seed.wrapping_add(u64::from(o) * 7919));
        norm += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    sum / norm
}

/// A scalar field sampled on a coarse grid and read back with bilinear interpolation.
#[derive(Debug, Clone)]
pub(crate) struct CoarseField {
    /// Grid step in world pixels.
    pub step: usize,
    /// Grid width (samples).
    pub gw: usize,
    /// Grid height (samples).
    pub gh: usize,
    /// Row-major samples.
    pub data: Vec<f32>,
}

impl CoarseField {
    /// Samples `f(col_px, row_px)` every `step` pixels over a `width x height` pixel map.
    pub fn new(
        width: usize,
        height: usize,
        step: usize,
        f: impl Fn(f64, f64) -> f32 + Sync,
    ) -> Self {
        use rayon::prelude::*;
        let gw = width / step + 2;
        let gh = height / step + 2;
        let data: Vec<f32> = (0..gh)
            .into_par_iter()
            .flat_map_iter(|gy| {
                let f = &f;
                (0..gw).map(move |gx| f((gx * step) as f64, (gy * step) as f64))
            })
            .collect();
        CoarseField { step, gw, gh, data }
    }

    /// Bilinear value at pixel coordinates (col, row), clamped at the edges.
    #[inline]
    pub fn at(&self, col: f32, row: f32) -> f32 {
        let s = self.step as f32;
        let gx = (col / s).clamp(0.0, (self.gw - 1) as f32 - 1e-3);
        let gy = (row / s).clamp(0.0, (self.gh - 1) as f32 - 1e-3);
        let (x0, y0) = (gx as usize, gy as usize);
        let (tx, ty) = (gx - x0 as f32, gy - y0 as f32);
        let i = y0 * self.gw + x0;
        let a = self.data[i] + (self.data[i + 1] - self.data[i]) * tx;
        let b = self.data[i + self.gw] + (self.data[i + self.gw + 1] - self.data[i + self.gw]) * tx;
        a + (b - a) * ty
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_deterministic_bounded_and_seeded() {
        for i in 0..200 {
            let (x, y) = (i as f64 * 0.37, i as f64 * 0.11);
            let v = value_noise(x, y, 3);
            assert!((-1.0..=1.0).contains(&v));
            assert_eq!(v, value_noise(x, y, 3));
            assert!(fbm(x, y, 1, 4).abs() <= 1.0);
        }
        assert_ne!(value_noise(0.5, 0.5, 1), value_noise(0.5, 0.5, 2));
    }

    #[test]
    fn fast_floors_match_std() {
        for i in -2000..2000 {
            let x = i as f32 * 0.173 - 0.5;
            assert_eq!(floor_f32(x), x.floor(), "{x}");
            let y = i as f64 * 0.173 - 0.5;
            assert_eq!(floor_f64(y), y.floor(), "{y}");
        }
        assert_eq!(floor_f32(-3.0), -3.0);
        assert_eq!(floor_f64(7.0), 7.0);
    }

    #[test]
    fn coarse_field_interpolates() {
        let f = CoarseField::new(16, 16, 4, |c, r| (c + r) as f32);
        assert!((f.at(6.0, 2.0) - 8.0).abs() < 1e-4);
    }
}
