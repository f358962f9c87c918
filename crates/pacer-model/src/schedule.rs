//! The learning-rate schedule every training loop of the project uses (`pacer train`'s phases
//! and the baselines' loops): linear warm-up, then cosine decay to a floor.

/// Learning rate at step `s` (0-based) of a run of `steps` steps: a linear warm-up over the
/// first `warmup` steps to `peak` (step 0 already takes `peak / warmup`), then a cosine from
/// `peak` down to `peak * min_ratio` at the last step, held there after.
pub fn warmup_cosine(peak: f64, min_ratio: f64, warmup: u64, steps: u64, s: u64) -> f64 {
    if s < warmup {
        return peak * (s + 1) as f64 / warmup as f64;
    }
    let span = steps.saturating_sub(warmup).max(1) as f64;
    let t = ((s - warmup) as f64 / span).clamp(0.0, 1.0);
    let min = peak * min_ratio;
    min + (peak - min) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_points() {
        // peak 1, floor 0.1, 4 warm-up steps of 14.
        let lr = |s| warmup_cosine(1.0, 0.1, 4, 14, s);
        assert_eq!(lr(0), 0.25);
        assert_eq!(lr(3), 1.0);
        assert!((lr(4) - 1.0).abs() < 1e-12); // cos(0)
                                              // Half way through the decay (t = 5 / 10): the mean of peak and floor.
        assert!((lr(9) - 0.55).abs() < 1e-12);
        assert!((lr(14) - 0.1).abs() < 1e-12);
        assert!((lr(100) - 0.1).abs() < 1e-12);
        // No warm-up: the decay starts at the peak.
        assert_eq!(warmup_cosine(2.0, 0.5, 0, 10, 0), 2.0);
    }
}
