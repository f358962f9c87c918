//! Lens distortion models of ROS `CameraInfo`, on normalised coordinates (x/z, y/z in the
//! optical frame): `plumb_bob` (OpenCV's radial-tangential k1, k2, p1, p2, k3) and
//! `equidistant` (OpenCV's fisheye k1..k4). Forward as OpenCV's `projectPoints` and
//! `fisheye.projectPoints`; inverse by Newton's method.

use super::{CameraError, Result};

/// A lens model with its coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// An ideal pinhole (`plumb_bob` with all coefficients 0, or none given).
    None,
    /// OpenCV's radial-tangential model.
    PlumbBob {
        /// Radial r^2.
        k1: f64,
        /// Radial r^4.
        k2: f64,
        /// Tangential.
        p1: f64,
        /// Tangential.
        p2: f64,
        /// Radial r^6.
        k3: f64,
    },
    /// OpenCV's fisheye model: theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8).
    Equidistant {
        /// k1..k4.
        k: [f64; 4],
    },
}

impl Distortion {
    /// The model named `model` with `coeffs` as `CameraInfo.d` gives them.
    pub fn from_ros(model: &str, coeffs: &[f64]) -> Result<Distortion> {
        let n = coeffs.len();
        let d = match model {
            "plumb_bob" => {
                // ROS writes 5; OpenCV also takes 4 (k3 = 0); none means a pinhole.
                let c = match n {
                    0 => return Ok(Distortion::None),
                    4 | 5 => coeffs,
                    _ => {
                        return Err(CameraError::Invalid(format!(
                            "distortion_coefficients has {n} values; plumb_bob takes 5 (k1, k2, p1, p2, k3)"
                        )))
                    }
                };
                Distortion::PlumbBob {
                    k1: c[0],
                    k2: c[1],
                    p1: c[2],
                    p2: c[3],
                    k3: c.get(4).copied().unwrap_or(0.0),
                }
            }
            "equidistant" => {
                if n != 4 {
                    return Err(CameraError::Invalid(format!(
                        "distortion_coefficients has {n} values; equidistant takes 4 (k1, k2, k3, k4)"
                    )));
                }
                Distortion::Equidistant {
                    k: [coeffs[0], coeffs[1], coeffs[2], coeffs[3]],
                }
            }
            other => return Err(CameraError::UnknownModel(other.to_owned())),
        };
        d.check()?;
        // All zeros is the ideal pinhole; say so, so that such files compare equal to it.
        if d.coeffs().iter().all(|c| *c == 0.0) {
            return Ok(Distortion::None);
        }
        Ok(d)
    }

    /// `distortion_model` and `distortion_coefficients` as ROS writes them.
    pub fn to_ros(&self) -> (&'static str, Vec<f64>) {
        match *self {
            Distortion::None => ("plumb_bob", vec![0.0; 5]),
            Distortion::PlumbBob { k1, k2, p1, p2, k3 } => ("plumb_bob", vec![k1, k2, p1, p2, k3]),
            Distortion::Equidistant { k } => ("equidistant", k.to_vec()),
        }
    }

    fn coeffs(&self) -> Vec<f64> {
        self.to_ros().1
    }

    /// Every coefficient finite.
    pub fn check(&self) -> Result<()> {
        match self.coeffs().into_iter().find(|c| !c.is_finite()) {
            Some(c) => Err(CameraError::Invalid(format!(
                "distortion coefficient {c} is not a finite number"
            ))),
            None => Ok(()),
        }
    }

    /// Distorted normalised point of the undistorted one (a, b).
    pub fn distort(&self, a: f64, b: f64) -> (f64, f64) {
        match *self {
            Distortion::None => (a, b),
            Distortion::PlumbBob { k1, k2, p1, p2, k3 } => {
                let r2 = a * a + b * b;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                (
                    a * radial + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a),
                    b * radial + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b,
                )
            }
            Distortion::Equidistant { k } => {
                let r = a.hypot(b);
                if r < 1e-12 {
                    return (a, b);
                }
                let th = r.atan();
                let s = th / r * theta_poly(&k, th);
                (a * s, b * s)
            }
        }
    }

    /// Undistorted point whose distortion is (xd, yd); `None` where Newton's method does not
    /// converge (outside the region where the model is one-to-one).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        match *self {
            Distortion::None => Some((xd, yd)),
            Distortion::Equidistant { k } => {
                let rd = xd.hypot(yd);
                if rd < 1e-12 {
                    return Some((xd, yd));
                }
                // Solve theta_d(theta) = rd for theta in [0, pi/2).
                let mut th = rd.min(1.5);
                for _ in 0..50 {
                    let f = th * theta_poly(&k, th) - rd;
                    let df = theta_dpoly(&k, th);
                    if df <= 0.0 {
                        return None;
                    }
                    let step = f / df;
                    th = (th - step).clamp(0.0, std::f64::consts::FRAC_PI_2 - 1e-9);
                    if step.abs() < 1e-14 {
                        break;
                    }
                }
                let ok = (th * theta_poly(&k, th) - rd).abs() < 1e-9;
                let s = th.tan() / rd;
                ok.then_some((xd * s, yd * s))
            }
            Distortion::PlumbBob { .. } => {
                let (mut a, mut b) = (xd, yd);
                for _ in 0..50 {
                    let (fx, fy) = self.distort(a, b);
                    let (ex, ey) = (fx - xd, fy - yd);
                    if ex.hypot(ey) < 1e-14 {
                        break;
                    }
                    let h = 1e-7;
                    let (ax, ay) = self.distort(a + h, b);
                    let (bx, by) = self.distort(a, b + h);
                    let (j00, j10) = ((ax - fx) / h, (ay - fy) / h);
                    let (j01, j11) = ((bx - fx) / h, (by - fy) / h);
                    let det = j00 * j11 - j01 * j10;
                    if !(det.is_finite() && det.abs() > 1e-12) {
                        return None;
                    }
                    a -= (j11 * ex - j01 * ey) / det;
                    b -= (-j10 * ex + j00 * ey) / det;
                    if !(a.is_finite() && b.is_finite()) {
                        return None;
                    }
                }
                let (fx, fy) = self.distort(a, b);
                ((fx - xd).hypot(fy - yd) < 1e-9).then_some((a, b))
            }
        }
    }

    /// Largest undistorted radius (tan of the angle off the optical axis) up to which the
    /// radial part of the model keeps growing; beyond it the model folds back onto the image
    /// (a polynomial fitted to the image turns round past its corners) and means nothing.
    pub fn max_radius(&self) -> f64 {
        // Scanned far past any real lens (r = 20 is 87 degrees off axis).
        const R_SCAN: f64 = 20.0;
        match *self {
            Distortion::None => f64::INFINITY,
            Distortion::PlumbBob { k1, k2, k3, .. } => {
                let d = |r: f64| {
                    let r2 = r * r;
                    1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + r2 * 7.0 * k3))
                };
                first_nonpositive(d, R_SCAN).unwrap_or(f64::INFINITY)
            }
            Distortion::Equidistant { k } => {
                let d = |th: f64| theta_dpoly(&k, th);
                match first_nonpositive(d, std::f64::consts::FRAC_PI_2) {
                    Some(th) => th.tan(),
                    None => f64::INFINITY,
                }
            }
        }
    }
}

/// 1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8.
fn theta_poly(k: &[f64; 4], t: f64) -> f64 {
    let t2 = t * t;
    1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))
}

/// d/dt of t * theta_poly(t).
fn theta_dpoly(k: &[f64; 4], t: f64) -> f64 {
    let t2 = t * t;
    1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))
}

/// The first x in (0, end) where `d(x) <= 0` (a scan, then bisection), if any.
fn first_nonpositive(d: impl Fn(f64) -> f64, end: f64) -> Option<f64> {
    let n = 20_000;
    let mut prev = 0.0;
    for i in 1..=n {
        let x = end * i as f64 / n as f64;
        if d(x) <= 0.0 {
            let (mut lo, mut hi) = (prev, x);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if d(mid) <= 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return Some(lo);
        }
        prev = x;
    }
    None
}
