//! The node's tests, in one binary: CDR bytes against the `rosbags` serialiser, the pipeline
//! without DDS, the node's fused map against the benchmark's, and the node end to end against
//! Eclipse Cyclone DDS in a network namespace (per-frame grids; camera frames; the fused map and speed zones;
//! a hostile peer).

mod camera;
mod cdr;
mod fuse_interop;
mod fusion;
mod hostile;
mod interop;
mod pipeline;
