//! Perceptual colormap for cost heatmaps.
