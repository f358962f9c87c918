//! The DDS side: a ROS 2 node (`ros2-client` on RustDDS, no ROS install) that feeds the
//! [`Pipeline`] from its subscriptions and publishes its grids.
//!
//! One loop thread polls the subscriptions: contexts and masks first (so a frame that arrives
//! with a context change is costed under the new one), then it drains the BEV reader and keeps
//! only the newest frame, counting the others as dropped. The BEV reader keeps at most
//! [`BEV_DEPTH`] samples, so nothing queues without bound while a frame is processed. Frames
//! that never arrived whole show as gaps in their writer's numbering and are counted as lost
//! ([`crate::watch`]); complaints about bad input are logged at a rate limit.

use std::time::{Duration, Instant};

use ros2_client::ros2::{policy, QosPolicies, QosPolicyBuilder};
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions};

use crate::camera_input::{CameraChange, CameraInput};
use crate::msg::{CameraInfo, Image, OccupancyGrid, StringMsg, TfMessage};
use crate::pipeline::Pipeline;
use crate::watch::{Complaints, Gaps};

/// The shortest interval between two log lines about the same kind of bad input.
pub const COMPLAINT_INTERVAL: Duration = Duration::from_secs(5);

/// Samples the BEV reader holds: frames beyond it are overwritten by DDS, the rest are
/// drained and all but the newest counted as dropped.
pub const BEV_DEPTH: i32 = 4;

/// Topic names and the domain.
#[derive(Debug, Clone)]
pub struct Topics {
    /// `sensor_msgs/Image` BEV frames.
    pub bev: String,
    /// Optional `sensor_msgs/Image` mono8 mask.
    pub mask: Option<String>,
    /// `std_msgs/String` carrying a context YAML.
    pub context: String,
    /// `nav_msgs/OccupancyGrid` output.
    pub costmap: String,
    /// DDS domain (ROS_DOMAIN_ID).
    pub domain: u16,
    /// With `--fuse`: the fused map's settings ([`crate::fuse_node`]).
    pub fuse: Option<crate::fuse_node::FuseSettings>,
    /// With a camera: raw camera frames in ([`CameraSettings`]).
    pub camera: Option<CameraSettings>,
}

/// Raw camera frames in: where they and their calibration come from.
#[derive(Debug, Clone)]
pub struct CameraSettings {
    /// The camera at start (a camera file), or the wait for CameraInfo and `/tf_static`.
    pub input: CameraInput,
    /// `sensor_msgs/Image` camera frames; `None`: the BEV topic carries camera frames.
    pub frames: Option<String>,
    /// `sensor_msgs/CameraInfo`, if the calibration comes over DDS.
    pub info: Option<String>,
    /// `tf2_msgs/TFMessage` static transforms, if the mount comes from TF.
    pub tf_static: Option<String>,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            bev: "/pacer/bev".into(),
            mask: None,
            context: "/pacer/context".into(),
            costmap: "/pacer/costmap".into(),
            domain: 0,
            fuse: None,
            camera: None,
        }
    }
}

/// A ROS 2 name from a topic path: `/pacer/costmap` is namespace `/pacer`, base `costmap`.
pub fn topic_name(path: &str) -> Result<Name, String> {
    let (ns, base) = match path.rsplit_once('/') {
        Some(("", b)) => ("/", b),
        Some((ns, b)) => (ns, b),
        None => ("", path),
    };
    Name::new(ns, base).map_err(|e| format!("topic `{path}`: {e:?}"))
}

fn sensor_qos() -> QosPolicies {
    // Best effort matches camera publishers of either reliability; ROS's sensor-data profile.
    QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: BEV_DEPTH })
        .reliability(policy::Reliability::BestEffort)
        .durability(policy::Durability::Volatile)
        .build()
}

fn context_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: 4 })
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: ros2_client::ros2::Duration::from_millis(100),
        })
        .durability(policy::Durability::Volatile)
        .build()
}

/// Reliable + transient local, as `/tf_static` is published (latched).
fn tf_static_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: 16 })
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: ros2_client::ros2::Duration::from_millis(100),
        })
        .durability(policy::Durability::TransientLocal)
        .build()
}

/// Reliable + transient local, as Nav2's static layer subscribes to a map.
pub fn costmap_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: 1 })
        .reliability(policy::Reliability::Reliable {
            max_blocking_time: ros2_client::ros2::Duration::from_millis(100),
        })
        .durability(policy::Durability::TransientLocal)
        .build()
}

/// Counters of a run, logged as it goes.
#[derive(Debug, Default, Clone)]
pub struct Stats {
    /// Frames costed and published.
    pub published: u64,
    /// Frames skipped because a newer one had arrived.
    pub dropped: u64,
    /// Messages refused (bad encoding, size, context...).
    pub rejected: u64,
    /// Frames that never arrived whole (gaps in their writer's numbering): lost in transport,
    /// as a frame of many megabytes is, or overwritten in the reader's queue.
    pub lost: u64,
    /// Per-frame processing times, ms (the last 1000); with `--fuse`, fusing included.
    pub ms: std::collections::VecDeque<f64>,
    /// The fused map's counters, with `--fuse`.
    pub fuse: Option<crate::fuse_node::FuseStats>,
}

/// Takes every sample waiting on `sub`: the newest, how many older ones it replaced, and how
/// many never arrived (gaps in the numbering, recorded in `gaps`). Unreadable samples are
/// logged and counted in `rejected`.
fn newest<T: serde::de::DeserializeOwned + 'static>(
    sub: &ros2_client::Subscription<T>,
    topic: &str,
    rejected: &mut u64,
    gaps: &mut Gaps,
    complaints: &mut Complaints,
) -> (Option<T>, u64, u64) {
    let (mut last, mut skipped, mut lost) = (None, 0, 0);
    loop {
        match sub.take() {
            Ok(Some((m, info))) => {
                let id = info.sample_identity();
                lost += gaps.record(id.writer_guid, id.sequence_number.into());
                if last.replace(m).is_some() {
                    skipped += 1;
                }
            }
            Ok(None) => return (last, skipped, lost),
            Err(e) => {
                *rejected += 1;
                complaints.warn("unreadable", || {
                    format!("{topic}: unreadable message: {e:?}")
                });
            }
        }
    }
}

/// A subscription to `path` of type `package/Type`, if a path is given.
fn subscribe<T: serde::de::DeserializeOwned + 'static>(
    node: &mut Node,
    path: &Option<String>,
    (package, ty): (&str, &str),
    qos: &QosPolicies,
) -> Result<Option<ros2_client::Subscription<T>>, String> {
    let Some(path) = path else {
        return Ok(None);
    };
    let topic = node
        .create_topic(&topic_name(path)?, MessageTypeName::new(package, ty), qos)
        .map_err(|e| format!("{package}/{ty} topic {path}: {e:?}"))?;
    node.create_subscription::<T>(&topic, None)
        .map(Some)
        .map_err(|e| format!("{package}/{ty} subscription {path}: {e:?}"))
}

/// Runs the node until `stop` returns true (checked every loop).
pub fn run(
    mut pipeline: Pipeline,
    topics: &Topics,
    stop: &dyn Fn() -> bool,
) -> Result<Stats, String> {
    fn err(what: &'static str) -> impl Fn(ros2_client::ros2::CreateError) -> String {
        move |e| format!("{what}: {e:?}")
    }
    let context = Context::with_options(ContextOptions::new().domain_id(topics.domain))
        .map_err(err("DDS participant"))?;
    let mut node: Node = context
        .new_node(
            NodeName::new("/", "pacer").map_err(|e| format!("{e:?}"))?,
            NodeOptions::new(),
        )
        .map_err(|e| format!("node: {e:?}"))?;
    let image_type = || MessageTypeName::new("sensor_msgs", "Image");
    let bev_topic = node
        .create_topic(&topic_name(&topics.bev)?, image_type(), &sensor_qos())
        .map_err(err("BEV topic"))?;
    let bev_sub = node
        .create_subscription::<Image>(&bev_topic, None)
        .map_err(err("BEV subscription"))?;
    let mask_sub = match &topics.mask {
        None => None,
        Some(m) => {
            let t = node
                .create_topic(&topic_name(m)?, image_type(), &sensor_qos())
                .map_err(err("mask topic"))?;
            Some(
                node.create_subscription::<Image>(&t, None)
                    .map_err(err("mask subscription"))?,
            )
        }
    };
    let mut camera = topics.camera.clone();
    let (cam_frames, cam_info, cam_tf) = match &camera {
        None => (None, None, None),
        Some(c) => (
            subscribe::<Image>(
                &mut node,
                &c.frames,
                ("sensor_msgs", "Image"),
                &sensor_qos(),
            )?,
            subscribe::<CameraInfo>(
                &mut node,
                &c.info,
                ("sensor_msgs", "CameraInfo"),
                &sensor_qos(),
            )?,
            subscribe::<TfMessage>(
                &mut node,
                &c.tf_static,
                ("tf2_msgs", "TFMessage"),
                &tf_static_qos(),
            )?,
        ),
    };
    // Which topic carries camera frames (warped), and whether the BEV topic does.
    let cam_topic = camera
        .as_ref()
        .map(|c| c.frames.clone().unwrap_or_else(|| topics.bev.clone()));
    let bev_is_camera = camera.as_ref().is_some_and(|c| c.frames.is_none());
    let ctx_topic = node
        .create_topic(
            &topic_name(&topics.context)?,
            MessageTypeName::new("std_msgs", "String"),
            &context_qos(),
        )
        .map_err(err("context topic"))?;
    let ctx_sub = node
        .create_subscription::<StringMsg>(&ctx_topic, None)
        .map_err(err("context subscription"))?;
    let out_topic = node
        .create_topic(
            &topic_name(&topics.costmap)?,
            MessageTypeName::new("nav_msgs", "OccupancyGrid"),
            &costmap_qos(),
        )
        .map_err(err("costmap topic"))?;
    let publisher = node
        .create_publisher::<OccupancyGrid>(&out_topic, None)
        .map_err(err("costmap publisher"))?;
    tracing::info!(
        "pacer node: {} -> {}, context on {}, {} pairs in force",
        topics.bev,
        topics.costmap,
        topics.context,
        pipeline.pairs()
    );
    if let (Some(c), Some(t)) = (&camera, &cam_topic) {
        tracing::info!(
            "camera frames on {t} (warped into the BEV){}{}; {}",
            c.info
                .as_ref()
                .map_or(String::new(), |i| format!(", CameraInfo on {i}")),
            c.tf_static
                .as_ref()
                .map_or(String::new(), |i| format!(", mount from {i}")),
            c.input
                .camera()
                .map_or("waiting for the camera".into(), |_| {
                    "camera from the file in force".to_string()
                })
        );
    }
    let mut fuser = match topics.fuse.clone() {
        Some(f) => Some(crate::fuse_node::FuseOutput::new(&mut node, f)?),
        None => None,
    };
    let mut stats = Stats::default();
    let mut complaints = Complaints::new(COMPLAINT_INTERVAL);
    let (mut ctx_gaps, mut bev_gaps) = (Gaps::default(), Gaps::default());
    let (mut info_gaps, mut cam_gaps) = (Gaps::default(), Gaps::default());
    let mut last_log = Instant::now();
    while !stop() {
        let mut idle = true;
        if let Some(f) = &mut fuser {
            idle &= !f.poll_odometry();
        }
        // The newest context wins; a bad one is logged and the old one stays.
        let (newest_ctx, _, _) = newest(
            &ctx_sub,
            &topics.context,
            &mut stats.rejected,
            &mut ctx_gaps,
            &mut complaints,
        );
        if let Some(m) = newest_ctx {
            idle = false;
            match pipeline.set_context_yaml(&m.data) {
                Ok(n) => {
                    tracing::info!("{}: new context of {n} pairs in force", topics.context);
                    if let Some(f) = &mut fuser {
                        f.reset("a new context");
                    }
                }
                Err(e) => {
                    stats.rejected += 1;
                    complaints.warn("context", || {
                        format!(
                            "{}: context refused, the old one stays: {e}",
                            topics.context
                        )
                    });
                }
            }
        }
        if let Some(sub) = &mask_sub {
            while let Some(r) = sub.take().transpose() {
                idle = false;
                match r
                    .map_err(|e| format!("unreadable message: {e:?}"))
                    .and_then(|(m, _)| pipeline.set_mask(&m))
                {
                    Ok(()) => tracing::info!("new mask in force"),
                    Err(e) => {
                        stats.rejected += 1;
                        complaints.warn("mask", || format!("mask refused: {e}"));
                    }
                }
            }
        }
        if let Some(c) = camera.as_mut() {
            if let (Some(sub), Some(path)) = (&cam_tf, &c.tf_static) {
                while let Some(r) = sub.take().transpose() {
                    idle = false;
                    let r = r
                        .map_err(|e| format!("unreadable message: {e:?}"))
                        .and_then(|(m, _)| c.input.offer_tf(&m));
                    camera_news(r, &c.input, path, &mut stats, &mut complaints);
                }
            }
            if let (Some(sub), Some(path)) = (&cam_info, &c.info) {
                let (info, _, _) = newest(
                    sub,
                    path,
                    &mut stats.rejected,
                    &mut info_gaps,
                    &mut complaints,
                );
                if let Some(m) = info {
                    idle = false;
                    let r = c.input.offer_info(&m);
                    camera_news(r, &c.input, path, &mut stats, &mut complaints);
                }
            }
        }
        let mut frames = Vec::with_capacity(2);
        let (frame, skipped, lost) = newest(
            &bev_sub,
            &topics.bev,
            &mut stats.rejected,
            &mut bev_gaps,
            &mut complaints,
        );
        frames.extend(frame.map(|f| (f, bev_is_camera)));
        let (mut skipped, mut lost) = (skipped, lost);
        if let (Some(sub), Some(path)) = (&cam_frames, &cam_topic) {
            let (frame, s, l) = newest(
                sub,
                path,
                &mut stats.rejected,
                &mut cam_gaps,
                &mut complaints,
            );
            frames.extend(frame.map(|f| (f, true)));
            skipped += s;
            lost += l;
        }
        stats.dropped += skipped;
        if lost > 0 {
            stats.lost += lost;
            complaints.warn("lost", || {
                format!(
                    "{} frames in all never arrived whole (a frame of many MB sent best effort \
                     loses UDP fragments; send smaller frames)",
                    stats.lost
                )
            });
        }
        for (frame, is_camera) in frames {
            idle = false;
            let (topic, result) = match (&camera, is_camera) {
                (Some(c), true) => (
                    cam_topic.as_deref().unwrap_or(&topics.bev),
                    pipeline.process_camera(&frame, &c.input),
                ),
                _ => (topics.bev.as_str(), pipeline.process(&frame)),
            };
            match result {
                Ok(p) => {
                    if let Some(why) = &p.unmasked {
                        complaints.warn("unmasked", || format!("{topic}: {why}"));
                    }
                    if p.resized {
                        tracing::warn!(
                            "{topic}: the BEV is {} x {}, resized to the network's size",
                            frame.width,
                            frame.height
                        );
                    }
                    let published = publisher.publish(p.grid);
                    // After the per-frame grid is out, so that its latency stays; the fused
                    // map's work counts in the frame's processing time.
                    let fuse_ms = fuser
                        .as_mut()
                        .map_or(0.0, |f| f.frame(frame.header.stamp, &p.costmap));
                    if let Err(e) = published {
                        tracing::error!("{}: cannot publish: {e:?}", topics.costmap);
                    } else {
                        stats.published += 1;
                        if stats.ms.len() == 1000 {
                            stats.ms.pop_front();
                        }
                        stats.ms.push_back(p.ms + fuse_ms);
                        tracing::debug!("frame costed in {:.1} ms", p.ms);
                    }
                }
                Err(e) => {
                    stats.rejected += 1;
                    // Waiting for the camera is its own complaint, so that it does not hide
                    // a frame refused for its own fault.
                    let key = if e.starts_with("no camera yet") {
                        "no camera"
                    } else {
                        "frame"
                    };
                    complaints.warn(key, || format!("{topic}: frame refused: {e}"));
                }
            }
        }
        if last_log.elapsed() > Duration::from_secs(10) && !stats.ms.is_empty() {
            let mut ms: Vec<f64> = stats.ms.iter().copied().collect();
            ms.sort_by(f64::total_cmp);
            tracing::info!(
                "{} published, {} dropped, {} refused, {} lost; processing median {:.1} ms",
                stats.published,
                stats.dropped,
                stats.rejected,
                stats.lost,
                ms[ms.len() / 2]
            );
            last_log = Instant::now();
        }
        if idle {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    stats.fuse = fuser.map(|f| f.stats);
    Ok(stats)
}

/// Logs what a CameraInfo or `/tf_static` message did to the camera; a refused one counts as
/// rejected, and the camera in force stays.
fn camera_news(
    r: Result<CameraChange, String>,
    input: &CameraInput,
    topic: &str,
    stats: &mut Stats,
    complaints: &mut Complaints,
) {
    match r {
        Ok(CameraChange::Same) => {}
        Ok(CameraChange::New(what)) => {
            tracing::info!("{topic}: camera in force: {what}");
            if let Some(w) = input.low_coverage() {
                tracing::warn!("{topic}: {w}");
            }
        }
        Ok(CameraChange::Waiting(what)) => tracing::info!("{topic}: {what}"),
        Err(e) => {
            stats.rejected += 1;
            complaints.warn("camera", || {
                format!("{topic}: camera refused, the last good camera stays: {e}")
            });
        }
    }
}
