//! Costmap file formats.
