//! NumPy arrays in and out. Every input is checked here with an error that names the argument
//! and says what was expected and what came; inputs are copied into the library's types, so a
//! non-contiguous or reversed view is read correctly and nothing Python owns is held while
//! the GIL is released. Outputs are new arrays that own their memory, so they outlive the
//! model or world they came from.

use image::RgbImage;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pacer_core::Costmap;
use pyo3::prelude::*;

use crate::errors::arg_err;

/// What `obj` is, for messages: `a float64 array of shape (128, 256)`, or its Python type.
pub fn describe(obj: &Bound<'_, PyAny>) -> String {
    if let Ok(a) = obj.downcast::<numpy::PyUntypedArray>() {
        let dtype = a
            .dtype()
            .str()
            .map(|s| s.to_string())
            .unwrap_or_else(|_| "?".into());
        format!("a {dtype} array of shape {}", shape_text(a.shape()))
    } else {
        let ty = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into());
        format!("a {ty}")
    }
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// `obj` as a `T` array, or an error naming `arg` and what was `expected`.
fn typed<'py, T: numpy::Element>(
    arg: &str,
    obj: &Bound<'py, PyAny>,
    expected: &str,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    obj.downcast::<PyArrayDyn<T>>()
        .cloned()
        .map_err(|_| arg_err(arg, format!("expected {expected}, got {}", describe(obj))))
}

/// An `(H, W, 3)` uint8 RGB array as an image (copied; any strides).
pub fn rgb_arg(arg: &str, obj: &Bound<'_, PyAny>) -> PyResult<RgbImage> {
    let expected = "a uint8 array of shape (H, W, 3) (RGB)";
    let a = typed::<u8>(arg, obj, expected)?;
    let shape = a.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
        return Err(arg_err(
            arg,
            format!("expected {expected}, got {}", describe(obj)),
        ));
    }
    let (h, w) = (shape[0], shape[1]);
    let (Ok(w32), Ok(h32)) = (u32::try_from(w), u32::try_from(h)) else {
        return Err(arg_err(arg, format!("{w} x {h} pixels is too large")));
    };
    let ro = a.readonly();
    // One copy either way: a memcpy of a C-contiguous array, else element by element.
    let data: Vec<u8> = match ro.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => ro.as_array().iter().copied().collect(),
    };
    RgbImage::from_raw(w32, h32, data)
        .ok_or_else(|| arg_err(arg, "the pixels do not fill the image"))
}

/// An `(H, W)` validity mask (bool, or an integer type where non-zero is valid, as the CLI's
/// mask PNG) of exactly `(h, w)`.
pub fn mask_arg(arg: &str, obj: &Bound<'_, PyAny>, (h, w): (usize, usize)) -> PyResult<Vec<bool>> {
    let expected = format!("a bool array of shape ({h}, {w}) (the BEV's height and width)");
    let (shape, valid): (Vec<usize>, Vec<bool>) = if let Ok(a) = obj.downcast::<PyArrayDyn<bool>>()
    {
        let ro = a.readonly();
        let valid = match ro.as_slice() {
            Ok(s) => s.to_vec(),
            Err(_) => ro.as_array().iter().copied().collect(),
        };
        (a.shape().to_vec(), valid)
    } else if let Ok(a) = obj.downcast::<PyArrayDyn<u8>>() {
        let ro = a.readonly();
        (
            a.shape().to_vec(),
            ro.as_array().iter().map(|&v| v > 0).collect(),
        )
    } else {
        return Err(arg_err(
            arg,
            format!("expected {expected}, got {}", describe(obj)),
        ));
    };
    if shape != [h, w] {
        return Err(arg_err(
            arg,
            format!(
                "the mask is {} but the BEV is ({h}, {w}) (height, width); they must match",
                shape_text(&shape)
            ),
        ));
    }
    if let Some(problem) = pacer_model::fit::mask_problem(&valid) {
        return Err(arg_err(arg, problem));
    }
    Ok(valid)
}

/// An `(H, W)` float32 costmap array: costs in `[0, 1]`, NaN for unknown cells (the rule of
/// the CLI's `.npy` files), at `resolution` metres per cell.
pub fn costmap_arg(arg: &str, obj: &Bound<'_, PyAny>, resolution: f32) -> PyResult<Costmap> {
    let expected = "a float32 array of shape (H, W): costs in [0, 1], NaN for unknown cells";
    let a = typed::<f32>(arg, obj, expected)?;
    let shape = a.shape().to_vec();
    if shape.len() != 2 || shape[0] == 0 || shape[1] == 0 {
        return Err(arg_err(
            arg,
            format!("expected {expected}, got {}", describe(obj)),
        ));
    }
    let (h, w) = (shape[0], shape[1]);
    let ro = a.readonly();
    let view = ro.as_array();
    let mut cost = Vec::with_capacity(h * w);
    let mut valid = Vec::with_capacity(h * w);
    for (i, &x) in view.iter().enumerate() {
        if x.is_nan() {
            cost.push(0.0);
            valid.push(false);
        } else if !(0.0..=1.0).contains(&x) {
            return Err(arg_err(
                arg,
                format!("cost {x} at cell ({}, {}) is outside [0, 1]", i / w, i % w),
            ));
        } else {
            cost.push(x);
            valid.push(true);
        }
    }
    Ok(Costmap::new(h, w, cost, valid)
        .map_err(|e| arg_err(arg, e))?
        .with_geometry(resolution, [0.0, 0.0]))
}

/// A costmap as a new float32 `(H, W)` array, NaN where masked.
pub fn costmap_array<'py>(py: Python<'py>, map: &Costmap) -> Bound<'py, PyArray2<f32>> {
    let data: Vec<f32> = map
        .costs()
        .iter()
        .zip(map.mask())
        .map(|(&c, &v)| if v { c } else { f32::NAN })
        .collect();
    let arr = Array2::from_shape_vec((map.height(), map.width()), data)
        .expect("a costmap's cells fill its height x width");
    arr.into_pyarray(py)
}

/// An image as a new `(H, W, 3)` uint8 array.
pub fn rgb_array<'py>(py: Python<'py>, img: &RgbImage) -> Bound<'py, PyArray3<u8>> {
    let (w, h) = img.dimensions();
    numpy::ndarray::Array3::from_shape_vec((h as usize, w as usize, 3), img.as_raw().clone())
        .expect("an RGB image's bytes fill height x width x 3")
        .into_pyarray(py)
}

/// A row-major plane as a new `(h, w)` array.
pub fn plane_array<'py, T: numpy::Element>(
    py: Python<'py>,
    (h, w): (usize, usize),
    data: Vec<T>,
) -> Bound<'py, PyArray2<T>> {
    Array2::from_shape_vec((h, w), data)
        .expect("a plane's cells fill its height x width")
        .into_pyarray(py)
}

/// A finite number argument, or an error naming it (NaN and infinities are refused).
pub fn finite(arg: &str, x: f64) -> PyResult<f64> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(arg_err(arg, format!("must be a finite number, got {x}")))
    }
}
