//! The pacer ROS 2 node: BEV `sensor_msgs/Image` frames in, the costmap out as a
//! `nav_msgs/OccupancyGrid` that Nav2's costmap_2d reads, and the preference context replaced
//! at run time by a message carrying its YAML. Pure Rust (`ros2-client` on RustDDS): nothing
//! of ROS is installed to build, run or test it. See docs/ROS2.md.
//!
//! - [`msg`]: the message types, CDR-compatible with ROS's;
//! - [`convert`]: messages to BEVs and masks, costmaps to grids in the robot's frame;
//! - [`pipeline`]: the context in force and what is done with each message;
//! - [`node`]: the DDS participant, QoS, latest-frame-wins loop;
//! - [`fused`]: with `--fuse`, the frames' costs fused into a rolling map in `odom`, and the
//!   speed zones made from it; [`fuse_node`] its topics; [`nav_msg`] their message types.
//! - [`camera_input`]: raw camera frames in: the camera in force (file, CameraInfo,
//!   `/tf_static`) and its ground-plane warp into the BEV;
//! - [`context_dir`]: the folder a context received over DDS may read patches from;
//! - [`mask`]: the mask in force and the size rule for replacing it;
//! - [`watch`]: frames that never arrived whole, and rate-limited complaints.
//!
//! Its own crate, so that the `pacer` CLI does not carry a DDS stack.

pub mod camera_input;
pub mod context_dir;
pub mod convert;
pub mod fuse_node;
pub mod fused;
pub mod mask;
pub mod msg;
pub mod nav_msg;
pub mod node;
pub mod pipeline;
pub mod watch;
