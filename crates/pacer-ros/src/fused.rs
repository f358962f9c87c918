//! The node's memory with `--fuse`: every frame's costmap fused into a rolling window centred
//! on the robot in `odom`, by the benchmark's rule ([`pacer_data::FusedMap`], mean of every
//! observation), and what is published of it: the whole grid, the window changed since the
//! last publication (`map_msgs/OccupancyGridUpdate`), and a speed mask. Pure: no DDS here.
//!
//! - **Poses.** Each frame is placed at the newest odometry pose not after its stamp (else the
//!   oldest one held). Odometry with a non-finite or degenerate pose, or older than the last,
//!   is refused ([`OdomBuffer::push`]). A frame older than the last fused one is dropped; a
//!   frame whose pose is more than `max_jump_m` from the last fused frame's resets the map
//!   (the odometry was reset or jumped, and the old cells would be placed wrongly).
//! - **Rolling.** The window moves by whole cells (its corner stays on the `odom` grid, which
//!   costmap_2d expects) once the robot is more than `recentre_m` from its centre; the cells
//!   that stay in view keep their costs. Updates describe cells of the last full grid, so
//!   after a move the next publication is a full grid ([`RollingMap::needs_full`]).
//! - **Context change.** The memory is cleared ([`RollingMap::reset`]): costs made under
//!   different preferences are on different scales, and their mean would rank terrains by
//!   neither context. What the robot sees next is costed under the new context only.

use std::collections::VecDeque;

use pacer_core::costmap_io::{f32_shortest, OccupancyScale};
use pacer_core::{Costmap, InputLimits};
use pacer_data::{BevCamera, FusedMap, Fusion, Pose};

use crate::convert::GridGeometry;
use crate::msg::{Header, MapMetaData, OccupancyGrid, Point, Pose as RosPose, Quaternion, Time};
use crate::nav_msg::{CostmapFilterInfo, OccupancyGridUpdate, Odometry, SPEED_FILTER_PERCENT};

/// Settings of the fused map.
#[derive(Debug, Clone, PartialEq)]
pub struct FuseConfig {
    /// Side of the square window, metres.
    pub size_m: f64,
    /// Metres per cell.
    pub resolution: f32,
    /// Frame of the odometry and of the fused grid.
    pub frame_id: String,
    /// A pose further than this from the last fused frame's resets the map, metres.
    pub max_jump_m: f64,
    /// The window moves once the robot is this far from its centre, metres.
    pub recentre_m: f64,
    /// Slowest speed on the costliest terrain, percent (speed mask); `None`: no speed zones.
    pub min_speed_percent: Option<u8>,
}

impl Default for FuseConfig {
    fn default() -> Self {
        FuseConfig {
            size_m: 20.0,
            resolution: 0.05,
            frame_id: "odom".into(),
            max_jump_m: 2.0,
            recentre_m: 1.0,
            min_speed_percent: None,
        }
    }
}

/// Timestamp in nanoseconds.
pub fn nanos(t: Time) -> i64 {
    i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)
}

/// The planar pose (x, y, yaw) of an odometry message, or why it is refused.
pub fn planar_pose(msg: &Odometry) -> Result<Pose, String> {
    let p = msg.pose.pose.position;
    let q = msg.pose.pose.orientation;
    let all = [p.x, p.y, p.z, q.x, q.y, q.z, q.w];
    if !all.iter().all(|v| v.is_finite()) {
        return Err(format!(
            "odometry pose is not finite (position {:?}, orientation {:?})",
            [p.x, p.y, p.z],
            [q.x, q.y, q.z, q.w]
        ));
    }
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if n < 1e-6 {
        return Err("odometry orientation is a zero quaternion".into());
    }
    let (x, y, z, w) = (q.x / n, q.y / n, q.z / n, q.w / n);
    Ok(Pose {
        x: p.x,
        y: p.y,
        yaw: (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)),
    })
}

/// The latest odometry poses, oldest first.
#[derive(Debug, Default)]
pub struct OdomBuffer {
    poses: VecDeque<(i64, Pose)>,
}

impl OdomBuffer {
    /// Poses held.
    pub const DEPTH: usize = 256;

    /// Adds one message; a bad pose or a stamp older than the newest held is refused.
    pub fn push(&mut self, msg: &Odometry) -> Result<(), String> {
        let pose = planar_pose(msg)?;
        let t = nanos(msg.header.stamp);
        if let Some(&(last, _)) = self.poses.back() {
            if t < last {
                return Err(format!(
                    "odometry stamped {t} ns is older than the last ({last} ns); refused"
                ));
            }
        }
        if self.poses.len() == Self::DEPTH {
            self.poses.pop_front();
        }
        self.poses.push_back((t, pose));
        Ok(())
    }

    /// The newest pose stamped at or before `t`, else the oldest; `None` if empty.
    pub fn at(&self, t: i64) -> Option<Pose> {
        let i = self.poses.partition_point(|&(s, _)| s <= t);
        let k = i.saturating_sub(1);
        self.poses.get(k).map(|&(_, p)| p)
    }

    /// Forgets every pose.
    pub fn clear(&mut self) {
        self.poses.clear();
    }
}

/// What became of one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Fused {
    /// Written; this many cells.
    Written(usize),
    /// Written after the map was reset for the reason given.
    AfterReset(usize, String),
    /// Not written, for the reason given.
    Dropped(String),
}

/// The rolling fused map (see the module doc).
#[derive(Debug)]
pub struct RollingMap {
    cfg: FuseConfig,
    fused: FusedMap,
    last: Option<(i64, Pose)>,
    /// The window moved or was reset since the last full grid.
    needs_full: bool,
    /// Cells along each side.
    cells: usize,
}

impl RollingMap {
    /// An empty window; refused if larger than `limits` allow (`--max-image-side`).
    pub fn new(cfg: FuseConfig, limits: &InputLimits) -> Result<Self, String> {
        if !(cfg.resolution.is_finite() && cfg.resolution > 0.0) {
            return Err(format!(
                "fused resolution {} is not a positive number of metres",
                cfg.resolution
            ));
        }
        if !(cfg.size_m.is_finite() && cfg.size_m > 0.0) {
            return Err(format!("fused size {} m is not positive", cfg.size_m));
        }
        if !(cfg.max_jump_m > 0.0 && cfg.recentre_m >= 0.0) {
            return Err("the fused map's jump and recentre distances must be positive".into());
        }
        let cells = (cfg.size_m / f64::from(cfg.resolution)).round() as u64;
        if let Some(p) = limits.dims_problem("fused window", cells, cells) {
            return Err(format!(
                "{p} ({} m at {} m per cell; raise --max-image-side or shrink --fuse-size-m)",
                cfg.size_m, cfg.resolution
            ));
        }
        let cells = cells as usize;
        let fused =
            FusedMap::new(cells, cells, cfg.resolution, [0, 0]).map_err(|e| e.to_string())?;
        Ok(RollingMap {
            fused: fused.with_fusion(Fusion::Mean),
            cfg,
            last: None,
            needs_full: true,
            cells,
        })
    }

    /// The map as fused so far (row 0 at the top, lower-left corner at its origin).
    pub fn map(&self) -> &Costmap {
        &self.fused.map
    }

    /// Whether the next publication must be a full grid.
    pub fn needs_full(&self) -> bool {
        self.needs_full
    }

    /// Forgets everything seen (and the last frame's pose and stamp).
    pub fn reset(&mut self) {
        self.fused.clear();
        self.last = None;
        self.needs_full = true;
    }

    fn res(&self) -> f64 {
        f64::from(self.fused.map.resolution)
    }

    /// Moves the window so that the robot at `(x, y)` is within `recentre_m` of its centre.
    fn follow(&mut self, x: f64, y: f64, force: bool) -> Result<(), String> {
        let res = self.res();
        let half = (self.cells / 2) as f64 * res;
        let corner = self.fused.corner();
        let centre = [corner[0] as f64 * res + half, corner[1] as f64 * res + half];
        let off = (x - centre[0]).abs().max((y - centre[1]).abs());
        if !force && off <= self.cfg.recentre_m {
            return Ok(());
        }
        let want = [
            (x / res).floor() as i64 - (self.cells / 2) as i64,
            (y / res).floor() as i64 - (self.cells / 2) as i64,
        ];
        if want == corner {
            return Ok(());
        }
        self.fused
            .scroll(want[0] - corner[0], want[1] - corner[1])
            .map_err(|e| e.to_string())?;
        self.needs_full = true;
        Ok(())
    }

    /// Fuses the costmap of one frame seen from `pose` (the robot's, in `odom`) at `stamp`;
    /// `geo` says where the costmap lies in the robot's frame.
    pub fn fuse(&mut self, stamp: Time, pose: Pose, local: &Costmap, geo: &GridGeometry) -> Fused {
        let t = nanos(stamp);
        let mut reset = None;
        if let Some((last_t, last_p)) = self.last {
            if t < last_t {
                return Fused::Dropped(format!(
                    "frame stamped {t} ns is older than the last fused ({last_t} ns)"
                ));
            }
            let d = (pose.x - last_p.x).hypot(pose.y - last_p.y);
            if d > self.cfg.max_jump_m {
                reset = Some(format!(
                    "the robot moved {d:.2} m since the last frame, more than {} m: map reset",
                    self.cfg.max_jump_m
                ));
                self.reset();
            }
        }
        let first = self.last.is_none() && self.fused.map.mask().iter().all(|&v| !v);
        if let Err(e) = self.follow(pose.x, pose.y, first) {
            return Fused::Dropped(e);
        }
        let cam = BevCamera {
            height: local.height(),
            width: local.width(),
            // 0.05, not the f32's 0.05000000074505806: the benchmark's camera, bit for bit.
            cell_m: f32_shortest(geo.resolution),
            near_m: geo.origin_x,
            ..BevCamera::default()
        };
        // The fusion's view is centred on the robot's x axis; a rig whose BEV is not is
        // placed by moving the pose sideways.
        let side = geo.origin_y + 0.5 * local.width() as f64 * cam.cell_m;
        let pose = if side == 0.0 {
            pose
        } else {
            let (s, c) = pose.yaw.sin_cos();
            Pose {
                x: pose.x - side * s,
                y: pose.y + side * c,
                yaw: pose.yaw,
            }
        };
        let n = self.fused.observe(&cam, &pose, local, None);
        self.last = Some((t, pose));
        match reset {
            Some(why) => Fused::AfterReset(n, why),
            None => Fused::Written(n),
        }
    }

    fn header(&self, stamp: Time) -> Header {
        Header {
            stamp,
            frame_id: self.cfg.frame_id.clone(),
        }
    }

    /// The values `f` gives the grid cells `x0..x0 + w` by `y0..y0 + h` (grid x along +x,
    /// grid y along +y from the lower-left corner; the map's row 0 is the top), y outer.
    fn grid_values(
        &self,
        f: &dyn Fn(f32) -> i8,
        x0: usize,
        y0: usize,
        w: usize,
        h: usize,
    ) -> Vec<i8> {
        let n = self.cells;
        let (costs, mask) = (self.fused.map.costs(), self.fused.map.mask());
        let mut data = Vec::with_capacity(w * h);
        for gy in y0..y0 + h {
            let row = n - 1 - gy;
            for gx in x0..x0 + w {
                let k = row * n + gx;
                data.push(if mask[k] { f(costs[k]) } else { -1 });
            }
        }
        data
    }

    fn grid_of(&self, stamp: Time, f: &dyn Fn(f32) -> i8) -> OccupancyGrid {
        let n = self.cells;
        OccupancyGrid {
            header: self.header(stamp),
            info: MapMetaData {
                map_load_time: stamp,
                resolution: self.fused.map.resolution,
                width: n as u32,
                height: n as u32,
                origin: RosPose {
                    position: Point {
                        x: self.fused.map.origin[0],
                        y: self.fused.map.origin[1],
                        z: 0.0,
                    },
                    orientation: Quaternion::default(),
                },
            },
            data: self.grid_values(f, 0, 0, n, n),
        }
    }

    /// The whole window as an OccupancyGrid in `odom` (unobserved -1); clears the changed
    /// window, which the grid contains.
    pub fn full_grid(&mut self, stamp: Time, scale: &OccupancyScale) -> OccupancyGrid {
        self.fused.take_changed();
        self.needs_full = false;
        self.grid_of(stamp, &|c| scale.value(c) as i8)
    }

    /// The cells changed since the last grid or update, as an update of the last full grid;
    /// `None` if nothing changed or a full grid is due ([`Self::needs_full`]).
    pub fn update(&mut self, stamp: Time, scale: &OccupancyScale) -> Option<OccupancyGridUpdate> {
        if self.needs_full {
            return None;
        }
        let [r0, r1, c0, c1] = self.fused.take_changed()?;
        let n = self.cells;
        // Map rows r0..r1 (top first) are grid rows n - r1 .. n - r0 (bottom first).
        let (x, y, w, h) = (c0, n - r1, c1 - c0, r1 - r0);
        Some(OccupancyGridUpdate {
            header: self.header(stamp),
            x: x as i32,
            y: y as i32,
            width: w as u32,
            height: h as u32,
            data: self.grid_values(&|c| scale.value(c) as i8, x, y, w, h),
        })
    }

    /// The speed mask: full speed (100) on cost 0 down to `min_speed_percent` on cost 1,
    /// unobserved -1 (the filter keeps its last limit); `None` without speed zones.
    pub fn speed_mask(&self, stamp: Time) -> Option<OccupancyGrid> {
        let min = self.cfg.min_speed_percent?;
        Some(self.grid_of(stamp, &|c| speed_percent(c, min) as i8))
    }

    /// The `CostmapFilterInfo` of the speed mask on `mask_topic`: limit = mask value percent.
    pub fn filter_info(&self, stamp: Time, mask_topic: &str) -> CostmapFilterInfo {
        CostmapFilterInfo {
            header: self.header(stamp),
            filter_type: SPEED_FILTER_PERCENT,
            filter_mask_topic: mask_topic.to_string(),
            base: 0.0,
            multiplier: 1.0,
        }
    }
}

/// Percent of the maximum speed on cost `c`: 100 at cost 0, `min` at cost 1, linear between
/// (rounded; never 0, which SpeedFilter reads as "no limit").
pub fn speed_percent(c: f32, min: u8) -> u8 {
    let c = if c.is_nan() { 1.0 } else { c.clamp(0.0, 1.0) };
    let min = f32::from(min.clamp(1, 100));
    (100.0 - (100.0 - min) * c).round().clamp(min, 100.0) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odom(t: i32, x: f64, y: f64, yaw: f64) -> Odometry {
        Odometry {
            header: Header {
                stamp: Time { sec: t, nanosec: 0 },
                frame_id: "odom".into(),
            },
            pose: crate::nav_msg::PoseWithCovariance {
                pose: RosPose {
                    position: Point { x, y, z: 0.0 },
                    orientation: Quaternion {
                        x: 0.0,
                        y: 0.0,
                        z: (0.5 * yaw).sin(),
                        w: (0.5 * yaw).cos(),
                    },
                },
                ..Default::default()
            },
            ..Odometry::default()
        }
    }

    #[test]
    fn bad_odometry_is_refused_and_poses_are_picked_by_stamp() {
        let mut b = OdomBuffer::default();
        b.push(&odom(1, 1.0, 2.0, 0.5)).unwrap();
        b.push(&odom(3, 3.0, 2.0, -2.0)).unwrap();
        let p = b.at(nanos(Time { sec: 2, nanosec: 0 })).unwrap();
        assert_eq!((p.x, p.y), (1.0, 2.0));
        assert!((p.yaw - 0.5).abs() < 1e-12);
        assert!((b.at(i64::MAX).unwrap().yaw + 2.0).abs() < 1e-12);
        assert_eq!(b.at(0).unwrap().x, 1.0, "before the first: the oldest");
        assert!(b
            .push(&odom(2, 0.0, 0.0, 0.0))
            .unwrap_err()
            .contains("older"));
        assert!(b
            .push(&odom(4, f64::NAN, 0.0, 0.0))
            .unwrap_err()
            .contains("not finite"));
        let mut z = odom(5, 0.0, 0.0, 0.0);
        z.pose.pose.orientation.w = 0.0;
        assert!(b.push(&z).unwrap_err().contains("zero quaternion"));
    }

    #[test]
    fn a_window_over_the_limit_is_refused() {
        let e = RollingMap::new(
            FuseConfig::default(),
            &InputLimits::with_max_side(300).unwrap(),
        )
        .unwrap_err();
        assert!(e.contains("400") && e.contains("--max-image-side"), "{e}");
        assert!(RollingMap::new(FuseConfig::default(), &InputLimits::default()).is_ok());
    }

    #[test]
    fn speed_percent_runs_from_full_to_the_minimum() {
        assert_eq!(speed_percent(0.0, 30), 100);
        assert_eq!(speed_percent(1.0, 30), 30);
        assert_eq!(speed_percent(0.5, 30), 65);
        assert_eq!(speed_percent(1.0, 0), 1);
    }

    /// Frames, a jump, an old frame, a turn: the map remembers, drops and resets as the module
    /// doc says, and updates cover exactly the cells changed.
    #[test]
    fn the_rolling_map_remembers_resets_and_updates() {
        let cfg = FuseConfig {
            size_m: 4.0,
            resolution: 0.5,
            max_jump_m: 1.5,
            recentre_m: 0.4,
            ..FuseConfig::default()
        };
        let mut m = RollingMap::new(cfg, &InputLimits::default()).unwrap();
        // A 2 x 2 BEV of 0.5 m cells, 0.5 m ahead, centred.
        let geo = GridGeometry {
            origin_x: 0.5,
            origin_y: -0.5,
            resolution: 0.5,
            ..GridGeometry::default()
        };
        let local = Costmap::new(2, 2, vec![1.0, 1.0, 0.5, 0.5], vec![true; 4]).unwrap();
        let t = |s| Time { sec: s, nanosec: 0 };
        let p0 = Pose {
            x: 0.1,
            y: 0.1,
            yaw: 0.0,
        };
        assert_eq!(m.fuse(t(1), p0, &local, &geo), Fused::Written(4));
        let s = OccupancyScale::default();
        assert!(m.needs_full() && m.update(t(1), &s).is_none());
        let g = m.full_grid(t(1), &s);
        // 8 x 8 cells, corner at cell floor(0.1 / 0.5) - 4 = -4: origin -2 m.
        assert_eq!((g.info.width, g.info.height), (8, 8));
        assert_eq!(g.info.origin.position.x, -2.0);
        // The robot at (0.1, 0.1): BEV rows 0.5..1.5 m ahead are grid x 1, 2 -> cells 5, 6;
        // left -0.5..0.5 m is grid y -1..0 -> cells 3, 4. Near row cost 0.5 (49), far 1 (98).
        let at = |g: &OccupancyGrid, x: usize, y: usize| g.data[y * 8 + x];
        assert_eq!((at(&g, 5, 3), at(&g, 6, 4), at(&g, 4, 4)), (49, 98, -1));
        assert_eq!(g.data.iter().filter(|&&v| v >= 0).count(), 4);
        // An older frame is dropped.
        assert!(matches!(m.fuse(t(0), p0, &local, &geo), Fused::Dropped(_)));
        // The robot turns 90 degrees on the spot: the cells ahead before are still known, and
        // the update is the new view's 2 x 2 window.
        let turned = Pose {
            yaw: std::f64::consts::FRAC_PI_2,
            ..p0
        };
        assert_eq!(m.fuse(t(2), turned, &local, &geo), Fused::Written(4));
        let u = m.update(t(2), &s).unwrap();
        assert_eq!((u.x, u.y, u.width, u.height), (3, 5, 2, 2));
        assert_eq!(u.data, vec![49, 49, 98, 98]);
        let g = m.full_grid(t(2), &s);
        assert_eq!(
            (at(&g, 5, 3), at(&g, 6, 4)),
            (49, 98),
            "behind is remembered"
        );
        assert_eq!(g.data.iter().filter(|&&v| v >= 0).count(), 8);
        // A move of 1 m (> recentre 0.4) scrolls: a full grid is due, the cells stay in odom.
        let moved = Pose { x: 1.1, ..turned };
        assert_eq!(m.fuse(t(3), moved, &local, &geo), Fused::Written(4));
        assert!(m.needs_full() && m.update(t(3), &s).is_none());
        let g = m.full_grid(t(3), &s);
        assert_eq!(g.info.origin.position.x, -1.0);
        // The first view's near cell at odom cell (1, -1) was grid (5, 3), is (3, 3) now.
        assert_eq!(at(&g, 3, 3), 49);
        // A jump over 1.5 m resets the map.
        let far = Pose { x: 5.0, ..moved };
        assert!(matches!(
            m.fuse(t(4), far, &local, &geo),
            Fused::AfterReset(4, _)
        ));
        let g = m.full_grid(t(4), &s);
        assert_eq!(g.data.iter().filter(|&&v| v >= 0).count(), 4);
        let mask = RollingMap {
            cfg: FuseConfig {
                min_speed_percent: Some(40),
                ..m.cfg.clone()
            },
            ..m
        }
        .speed_mask(t(4))
        .unwrap();
        let mut vals: Vec<i8> = mask.data.iter().copied().filter(|&v| v >= 0).collect();
        vals.sort();
        assert_eq!(vals, vec![40, 40, 70, 70]);
    }
}
