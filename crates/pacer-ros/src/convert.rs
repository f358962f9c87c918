//! Between ROS messages and pacer's types: a `sensor_msgs/Image` to a BEV (or a mask), a
//! [`Costmap`] to a `nav_msgs/OccupancyGrid` in the robot's frame. Pure functions: every
//! wire-level mistake is an error message, never a panic.

use image::RgbImage;
use pacer_core::costmap_io::OccupancyScale;
use pacer_core::{Costmap, InputLimits};
use pacer_data::BevCamera;

use crate::msg::{Header, Image, MapMetaData, OccupancyGrid, Point, Pose, Quaternion, Time};

/// Bytes per pixel and whether red comes first, of the colour encodings the node reads.
fn layout(encoding: &str) -> Result<(usize, bool), String> {
    match encoding {
        "rgb8" => Ok((3, true)),
        "bgr8" => Ok((3, false)),
        "rgba8" => Ok((4, true)),
        "bgra8" => Ok((4, false)),
        "mono8" | "mono16" | "8UC1" | "16UC1" => Err(format!(
            "encoding `{encoding}` is grayscale; pacer reads colour BEVs (rgb8, bgr8, rgba8, bgra8)"
        )),
        other => Err(format!(
            "encoding `{other}` is not supported; send rgb8, bgr8, rgba8 or bgra8"
        )),
    }
}

/// Checks `height`, `width`, `step` and the data length of an image of `bpp` bytes per pixel.
fn check_shape(msg: &Image, bpp: usize, limits: &InputLimits) -> Result<(), String> {
    if let Some(p) = limits.dims_problem("image", u64::from(msg.width), u64::from(msg.height)) {
        return Err(p);
    }
    let row = msg.width as usize * bpp;
    if (msg.step as usize) < row {
        return Err(format!(
            "step {} is less than width x {bpp} bytes = {row} for `{}`",
            msg.step, msg.encoding
        ));
    }
    let want = msg.step as usize * msg.height as usize;
    if msg.data.len() != want {
        return Err(format!(
            "data has {} bytes, but step x height is {} x {} = {want}",
            msg.data.len(),
            msg.step,
            msg.height
        ));
    }
    Ok(())
}

/// The BEV in an image message: colour encodings only, shape checked against the data.
pub fn bev_of(msg: &Image, limits: &InputLimits) -> Result<RgbImage, String> {
    let (bpp, rgb) = layout(&msg.encoding)?;
    check_shape(msg, bpp, limits)?;
    let (w, h) = (msg.width, msg.height);
    if msg.encoding == "rgb8" && msg.step == w * 3 {
        // The common case is already the layout `RgbImage` holds.
        return RgbImage::from_raw(w, h, msg.data.clone())
            .ok_or_else(|| "rgb8 data does not fill the image".to_string());
    }
    let mut out = RgbImage::new(w, h);
    for y in 0..h as usize {
        let row = &msg.data[y * msg.step as usize..];
        for x in 0..w as usize {
            let p = &row[x * bpp..x * bpp + 3];
            let px = if rgb {
                [p[0], p[1], p[2]]
            } else {
                [p[2], p[1], p[0]]
            };
            out.put_pixel(x as u32, y as u32, image::Rgb(px));
        }
    }
    Ok(out)
}

/// A validity mask in an image message: `mono8`, non-zero = valid.
pub fn mask_of(msg: &Image, limits: &InputLimits) -> Result<Vec<bool>, String> {
    if msg.encoding != "mono8" {
        return Err(format!(
            "a mask is mono8 (non-zero = valid), not `{}`",
            msg.encoding
        ));
    }
    check_shape(msg, 1, limits)?;
    let (w, h) = (msg.width as usize, msg.height as usize);
    Ok((0..h)
        .flat_map(|y| {
            msg.data[y * msg.step as usize..][..w]
                .iter()
                .map(|&v| v > 0)
        })
        .collect())
}

/// Where the costmap lies in the robot's frame (x forward, y left): the corner of the BEV's
/// near-right cell and the cell size. The default is the data engine's camera: the BEV starts
/// `near_m` ahead of the robot and is centred on it.
#[derive(Debug, Clone, PartialEq)]
pub struct GridGeometry {
    /// Frame of the published grid.
    pub frame_id: String,
    /// x of the grid's origin (the BEV's near edge), metres.
    pub origin_x: f64,
    /// y of the grid's origin (the BEV's right edge), metres.
    pub origin_y: f64,
    /// Metres per cell.
    pub resolution: f32,
    /// Costs to occupancy values (0..=98 by default, as the map_server export).
    pub scale: OccupancyScale,
}

impl Default for GridGeometry {
    fn default() -> Self {
        let cam = BevCamera::default();
        GridGeometry {
            frame_id: "base_link".into(),
            origin_x: cam.near_m,
            origin_y: -0.5 * cam.width as f64 * cam.cell_m,
            resolution: cam.cell_m as f32,
            scale: OccupancyScale::default(),
        }
    }
}

/// The costmap as an occupancy grid in the robot's frame: grid x runs forward (BEV rows, far
/// row last), grid y to the left (BEV columns, right column first), so the grid needs no
/// rotation (costmap_2d ignores an origin's orientation). Costs are graded by the geometry's
/// [`OccupancyScale`] (`round(98 c)` by default) exactly as the map_server export, masked
/// cells -1 (unknown).
pub fn occupancy_grid(map: &Costmap, stamp: Time, geo: &GridGeometry) -> OccupancyGrid {
    let (h, w) = (map.height(), map.width());
    let mut data = vec![-1i8; h * w];
    let (costs, mask) = (map.costs(), map.mask());
    // Grid cell (i forward, j left) is BEV pixel (row h-1-i, col w-1-j); grid width is h.
    for j in 0..w {
        for i in 0..h {
            let k = (h - 1 - i) * w + (w - 1 - j);
            if mask[k] {
                data[j * h + i] = geo.scale.value(costs[k]) as i8;
            }
        }
    }
    OccupancyGrid {
        header: Header {
            stamp,
            frame_id: geo.frame_id.clone(),
        },
        info: MapMetaData {
            map_load_time: stamp,
            resolution: geo.resolution,
            width: h as u32,
            height: w as u32,
            origin: Pose {
                position: Point {
                    x: geo.origin_x,
                    y: geo.origin_y,
                    z: 0.0,
                },
                orientation: Quaternion::default(),
            },
        },
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(encoding: &str, w: u32, h: u32, bpp: u32, data: Vec<u8>) -> Image {
        Image {
            encoding: encoding.into(),
            width: w,
            height: h,
            step: w * bpp,
            data,
            ..Image::default()
        }
    }

    #[test]
    fn colour_orders_and_padding_are_read_and_mistakes_named() {
        let l = InputLimits::default();
        let bgr = img("bgr8", 2, 1, 3, vec![1, 2, 3, 4, 5, 6]);
        assert_eq!(bev_of(&bgr, &l).unwrap().get_pixel(1, 0).0, [6, 5, 4]);
        let mut rgba = img("rgba8", 1, 2, 4, vec![9, 8, 7, 0, 1, 2, 3, 0, 0, 0]);
        rgba.step = 5; // one padding byte per row
        assert_eq!(bev_of(&rgba, &l).unwrap().get_pixel(0, 1).0, [2, 3, 0]);
        for (m, want) in [
            (img("mono8", 2, 2, 1, vec![0; 4]), "grayscale"),
            (img("yuv422", 2, 2, 2, vec![0; 8]), "not supported"),
            (img("rgb8", 0, 2, 3, vec![]), "empty"),
            (img("rgb8", 2, 2, 3, vec![0; 5]), "data has 5 bytes"),
            (
                Image {
                    step: 4,
                    ..img("rgb8", 2, 2, 3, vec![0; 8])
                },
                "step 4 is less",
            ),
            (img("rgb8", 100_000, 1, 3, vec![]), "above the limit"),
        ] {
            let e = bev_of(&m, &l).unwrap_err();
            assert!(e.contains(want), "{want}: {e}");
        }
        let mask = mask_of(&img("mono8", 2, 1, 1, vec![0, 7]), &l).unwrap();
        assert_eq!(mask, vec![false, true]);
        assert!(mask_of(&img("rgb8", 1, 1, 3, vec![0; 3]), &l)
            .unwrap_err()
            .contains("mono8"));
    }

    /// A hand-checked 2 x 3 costmap: the far-left BEV pixel is the grid's last cell.
    #[test]
    fn the_grid_is_the_bev_in_the_robot_frame() {
        // BEV rows: row 0 far. Costs 0.0 .. 1.0; the middle of row 1 masked.
        let cost = vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0];
        let valid = vec![true, true, true, true, false, true];
        let map = Costmap::new(2, 3, cost, valid).unwrap();
        let geo = GridGeometry::default();
        let g = occupancy_grid(&map, Time { sec: 5, nanosec: 6 }, &geo);
        assert_eq!((g.info.width, g.info.height), (2, 3));
        // Grid (i, j) = data[j * 2 + i] is BEV (row 1 - i, col 2 - j).
        // round(98 c): j = 0 (right column, col 2): near (row 1) 1.0 -> 98, far (row 0) 0.4 ->
        // 39.2 -> 39. j = 1 (col 1): near masked -> -1, far 0.2 -> 19.6 -> 20. j = 2 (col 0):
        // 0.6 -> 58.8 -> 59, 0.0 -> 0.
        assert_eq!(g.data, vec![98, 39, -1, 20, 59, 0]);
        assert_eq!(g.header.stamp, Time { sec: 5, nanosec: 6 });
        assert_eq!(g.header.frame_id, "base_link");
        assert!((g.info.origin.position.x - 0.40).abs() < 1e-9);
        assert!(
            (g.info.origin.position.y + 6.4).abs() < 1e-9,
            "{}",
            g.info.origin.position.y
        );
        // --max-value 50 --lethal-above 0.9: 1.0 -> 100, 0.4 -> 20, 0.2 -> 10, 0.6 -> 30.
        let geo = GridGeometry {
            scale: OccupancyScale::new(50, Some(0.9)).unwrap(),
            ..geo
        };
        let g = occupancy_grid(&map, Time::default(), &geo);
        assert_eq!(g.data, vec![100, 20, -1, 10, 30, 0]);
    }
}
