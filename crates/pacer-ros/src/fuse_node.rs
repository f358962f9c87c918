//! The DDS side of `--fuse`: the odometry subscription and the publishers of the fused grid,
//! its updates, and the speed zones, around a [`RollingMap`]. The node's loop calls
//! [`FuseOutput::poll_odometry`] every turn, [`FuseOutput::frame`] with each costed frame and
//! [`FuseOutput::reset`] on a context change; rates are kept here.
//!
//! | topic (default) | type | QoS |
//! |---|---|---|
//! | `/odom` in | `nav_msgs/Odometry` | best effort, volatile, keep last 50 |
//! | `/pacer/costmap_fused` out | `nav_msgs/OccupancyGrid` in `odom`, every `1 / rate` s | reliable, transient local, keep last 1 |
//! | `/pacer/costmap_fused_updates` out | `map_msgs/OccupancyGridUpdate`, at most `update_hz` | reliable, volatile, keep last 10 |
//! | `/pacer/speed_mask` out (with speed zones) | `nav_msgs/OccupancyGrid`, with each full grid | reliable, transient local, keep last 1 |
//! | `/pacer/costmap_filter_info` out (with speed zones) | `nav2_msgs/CostmapFilterInfo`, once | reliable, transient local, keep last 1 |

use std::time::{Duration, Instant};

use pacer_core::costmap_io::OccupancyScale;
use pacer_core::{Costmap, InputLimits};
use ros2_client::ros2::{policy, QosPolicies, QosPolicyBuilder};
use ros2_client::{MessageTypeName, Node, Publisher, Subscription};

use crate::convert::GridGeometry;
use crate::fused::{FuseConfig, Fused, OdomBuffer, RollingMap};
use crate::msg::{OccupancyGrid, Time};
use crate::nav_msg::{CostmapFilterInfo, OccupancyGridUpdate, Odometry};
use crate::node::{costmap_qos, topic_name};

/// Everything `--fuse` needs: the map's settings, topics and rates.
#[derive(Debug, Clone)]
pub struct FuseSettings {
    /// The rolling map.
    pub map: FuseConfig,
    /// `nav_msgs/Odometry` input.
    pub odom_topic: String,
    /// The fused grid; its updates go on `<topic>_updates` (costmap_2d's convention).
    pub fused_topic: String,
    /// Full grids per second.
    pub rate_hz: f64,
    /// Updates per second at most.
    pub update_hz: f64,
    /// The speed mask topic (with speed zones).
    pub speed_mask_topic: String,
    /// The `CostmapFilterInfo` topic (with speed zones).
    pub filter_info_topic: String,
    /// Costs to grid values (as the per-frame grid).
    pub scale: OccupancyScale,
    /// Where a frame's costmap lies in the robot's frame (as the per-frame grid).
    pub geometry: GridGeometry,
    /// Size limits (the window must fit `--max-image-side`).
    pub limits: InputLimits,
}

impl Default for FuseSettings {
    fn default() -> Self {
        FuseSettings {
            map: FuseConfig::default(),
            odom_topic: "/odom".into(),
            fused_topic: "/pacer/costmap_fused".into(),
            rate_hz: 5.0,
            update_hz: 30.0,
            speed_mask_topic: "/pacer/speed_mask".into(),
            filter_info_topic: "/pacer/costmap_filter_info".into(),
            scale: OccupancyScale::default(),
            geometry: GridGeometry::default(),
            limits: InputLimits::default(),
        }
    }
}

/// Counters of the fused map.
#[derive(Debug, Default, Clone)]
pub struct FuseStats {
    /// Frames fused.
    pub fused: u64,
    /// Frames not fused (no odometry yet, older than the last).
    pub dropped: u64,
    /// Map resets (jumps, contexts).
    pub resets: u64,
    /// Odometry messages refused.
    pub bad_odometry: u64,
    /// Full grids published.
    pub grids: u64,
    /// Updates published.
    pub updates: u64,
    /// Per-frame time of the fused map (fusing, and publishing what is due), ms (the last
    /// 1000).
    pub ms: std::collections::VecDeque<f64>,
}

fn odom_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: 50 })
        .reliability(policy::Reliability::BestEffort)
        .durability(policy::Durability::Volatile)
        .build()
}

fn update_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: 10 })
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: ros2_client::ros2::Duration::from_millis(100),
        })
        .durability(policy::Durability::Volatile)
        .build()
}

/// The fused map with its subscriptions and publishers.
pub struct FuseOutput {
    settings: FuseSettings,
    map: RollingMap,
    odom: OdomBuffer,
    odom_sub: Subscription<Odometry>,
    grid_pub: Publisher<OccupancyGrid>,
    update_pub: Publisher<OccupancyGridUpdate>,
    mask_pub: Option<Publisher<OccupancyGrid>>,
    /// Kept: a dropped writer takes its transient-local sample with it.
    _info_pub: Option<Publisher<CostmapFilterInfo>>,
    last_full: Option<Instant>,
    last_update: Option<Instant>,
    /// Counters.
    pub stats: FuseStats,
}

impl FuseOutput {
    /// Subscribes and advertises on `node`; the window is checked against the limits first.
    pub fn new(node: &mut Node, settings: FuseSettings) -> Result<Self, String> {
        let map = RollingMap::new(settings.map.clone(), &settings.limits)?;
        let err =
            |what: &'static str| move |e: ros2_client::ros2::CreateError| format!("{what}: {e:?}");
        let grid_type = || MessageTypeName::new("nav_msgs", "OccupancyGrid");
        let t = node
            .create_topic(
                &topic_name(&settings.odom_topic)?,
                MessageTypeName::new("nav_msgs", "Odometry"),
                &odom_qos(),
            )
            .map_err(err("odometry topic"))?;
        let odom_sub = node
            .create_subscription::<Odometry>(&t, None)
            .map_err(err("odometry subscription"))?;
        let t = node
            .create_topic(
                &topic_name(&settings.fused_topic)?,
                grid_type(),
                &costmap_qos(),
            )
            .map_err(err("fused topic"))?;
        let grid_pub = node
            .create_publisher::<OccupancyGrid>(&t, None)
            .map_err(err("fused publisher"))?;
        let t = node
            .create_topic(
                &topic_name(&format!("{}_updates", settings.fused_topic))?,
                MessageTypeName::new("map_msgs", "OccupancyGridUpdate"),
                &update_qos(),
            )
            .map_err(err("updates topic"))?;
        let update_pub = node
            .create_publisher::<OccupancyGridUpdate>(&t, None)
            .map_err(err("updates publisher"))?;
        let (mask_pub, info_pub) = match settings.map.min_speed_percent {
            None => (None, None),
            Some(_) => {
                let t = node
                    .create_topic(
                        &topic_name(&settings.speed_mask_topic)?,
                        grid_type(),
                        &costmap_qos(),
                    )
                    .map_err(err("speed mask topic"))?;
                let mask = node
                    .create_publisher::<OccupancyGrid>(&t, None)
                    .map_err(err("speed mask publisher"))?;
                let t = node
                    .create_topic(
                        &topic_name(&settings.filter_info_topic)?,
                        MessageTypeName::new("nav2_msgs", "CostmapFilterInfo"),
                        &costmap_qos(),
                    )
                    .map_err(err("filter info topic"))?;
                let info = node
                    .create_publisher::<CostmapFilterInfo>(&t, None)
                    .map_err(err("filter info publisher"))?;
                // Transient local: published once, late subscribers get it too.
                info.publish(map.filter_info(Time::default(), &settings.speed_mask_topic))
                    .map_err(|e| format!("filter info: {e:?}"))?;
                (Some(mask), Some(info))
            }
        };
        Ok(FuseOutput {
            settings,
            map,
            odom: OdomBuffer::default(),
            odom_sub,
            grid_pub,
            update_pub,
            mask_pub,
            _info_pub: info_pub,
            last_full: None,
            last_update: None,
            stats: FuseStats::default(),
        })
    }

    /// Takes the odometry waiting; returns whether there was any. Bad messages are logged.
    pub fn poll_odometry(&mut self) -> bool {
        let mut any = false;
        loop {
            match self.odom_sub.take() {
                Ok(Some((m, _))) => {
                    any = true;
                    if let Err(e) = self.odom.push(&m) {
                        self.stats.bad_odometry += 1;
                        tracing::error!("{}: {e}", self.settings.odom_topic);
                    }
                }
                Ok(None) => return any,
                Err(e) => {
                    self.stats.bad_odometry += 1;
                    tracing::error!("{}: unreadable message: {e:?}", self.settings.odom_topic);
                }
            }
        }
    }

    /// Forgets the map (a context change: see [`crate::fused`] for why).
    pub fn reset(&mut self, why: &str) {
        self.map.reset();
        self.stats.resets += 1;
        tracing::info!("{}: map cleared: {why}", self.settings.fused_topic);
    }

    /// Fuses one costed frame and publishes what is due; returns the time it took, ms.
    pub fn frame(&mut self, stamp: Time, costmap: &Costmap) -> f64 {
        let t0 = Instant::now();
        let Some(pose) = self.odom.at(crate::fused::nanos(stamp)) else {
            self.stats.dropped += 1;
            tracing::warn!(
                "{}: no odometry on {} yet; frame not fused",
                self.settings.fused_topic,
                self.settings.odom_topic
            );
            return t0.elapsed().as_secs_f64() * 1e3;
        };
        match self.map.fuse(stamp, pose, costmap, &self.settings.geometry) {
            Fused::Written(_) => self.stats.fused += 1,
            Fused::AfterReset(_, why) => {
                self.stats.fused += 1;
                self.stats.resets += 1;
                tracing::warn!("{}: {why}", self.settings.odom_topic);
            }
            Fused::Dropped(why) => {
                self.stats.dropped += 1;
                tracing::warn!("{}: {why}", self.settings.fused_topic);
            }
        }
        self.publish(stamp);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if self.stats.ms.len() == 1000 {
            self.stats.ms.pop_front();
        }
        self.stats.ms.push_back(ms);
        ms
    }

    fn due(last: Option<Instant>, hz: f64) -> bool {
        last.is_none_or(|t| t.elapsed() >= Duration::from_secs_f64(1.0 / hz))
    }

    /// A full grid (and mask) when due or needed, else an update when due.
    fn publish(&mut self, stamp: Time) {
        let scale = self.settings.scale;
        if self.map.needs_full() || Self::due(self.last_full, self.settings.rate_hz) {
            let grid = self.map.full_grid(stamp, &scale);
            match self.grid_pub.publish(grid) {
                Ok(()) => self.stats.grids += 1,
                Err(e) => tracing::error!("{}: cannot publish: {e:?}", self.settings.fused_topic),
            }
            if let (Some(p), Some(mask)) = (&self.mask_pub, self.map.speed_mask(stamp)) {
                if let Err(e) = p.publish(mask) {
                    tracing::error!("{}: cannot publish: {e:?}", self.settings.speed_mask_topic);
                }
            }
            self.last_full = Some(Instant::now());
            self.last_update = self.last_full;
        } else if Self::due(self.last_update, self.settings.update_hz) {
            if let Some(u) = self.map.update(stamp, &scale) {
                match self.update_pub.publish(u) {
                    Ok(()) => self.stats.updates += 1,
                    Err(e) => tracing::error!(
                        "{}_updates: cannot publish: {e:?}",
                        self.settings.fused_topic
                    ),
                }
                self.last_update = Some(Instant::now());
            }
        }
    }
}
