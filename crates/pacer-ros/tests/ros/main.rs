//! The node's tests, in one binary: CDR bytes against the `rosbags` serialiser, the pipeline
//! without DDS, and the node end to end against Eclipse Cyclone DDS in a network namespace,
//! also against a hostile peer.

mod cdr;
mod hostile;
mod interop;
mod pipeline;
