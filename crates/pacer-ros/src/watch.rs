//! What the node notices about its input without trusting it: frames that never arrived whole,
//! and a rate limit for the log lines bad input causes.
//!
//! - [`Gaps`]: a DDS writer numbers its samples; a gap in the numbers the BEV reader takes is a
//!   frame that never reached the node. That is how an oversized frame shows: sent best effort
//!   in thousands of UDP fragments, some are lost and RustDDS never completes the sample, so
//!   the node sees nothing of it but the gap.
//! - [`RateLimit`]: a flood of bad messages must not become a flood of log lines; the first is
//!   logged at once, then at most one line per interval with the count of those left out.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use ros2_client::rustdds::GUID;

/// The last sequence number taken from each writer.
#[derive(Debug, Default)]
pub struct Gaps {
    last: HashMap<GUID, i64>,
}

impl Gaps {
    /// Records sample `sn` of `writer`; returns how many of its samples were skipped since the
    /// last one taken (0 for the first sample of a writer, or one out of order).
    pub fn record(&mut self, writer: GUID, sn: i64) -> u64 {
        match self.last.insert(writer, sn) {
            Some(prev) if sn > prev => (sn - prev - 1) as u64,
            Some(prev) => {
                // Out of order or repeated: keep the highest seen.
                self.last.insert(writer, prev);
                0
            }
            None => 0,
        }
    }
}

/// Lets a line through at most once per interval, counting the ones held back.
#[derive(Debug)]
pub struct RateLimit {
    every: Duration,
    last: Option<Instant>,
    held: u64,
}

impl RateLimit {
    /// At most one line per `every`.
    pub fn new(every: Duration) -> Self {
        RateLimit {
            every,
            last: None,
            held: 0,
        }
    }

    /// Whether to log now; if so, how many lines were held back since the last one.
    pub fn allow(&mut self, now: Instant) -> Option<u64> {
        match self.last {
            Some(t) if now.duration_since(t) < self.every => {
                self.held += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.held))
            }
        }
    }
}

/// One [`RateLimit`] per kind of complaint, so a flood of one kind does not hide another.
#[derive(Debug)]
pub struct Complaints {
    every: Duration,
    kinds: HashMap<&'static str, RateLimit>,
}

impl Complaints {
    /// At most one line per kind per `every`.
    pub fn new(every: Duration) -> Self {
        Complaints {
            every,
            kinds: HashMap::new(),
        }
    }

    /// Logs `line` as a warning under `kind` unless that kind was logged within the interval.
    pub fn warn(&mut self, kind: &'static str, line: impl FnOnce() -> String) {
        let every = self.every;
        let limit = self
            .kinds
            .entry(kind)
            .or_insert_with(|| RateLimit::new(every));
        if let Some(held) = limit.allow(Instant::now()) {
            if held > 0 {
                tracing::warn!("{} ({held} more like it not logged)", line());
            } else {
                tracing::warn!("{}", line());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_the_samples_that_never_came() {
        let mut g = Gaps::default();
        let (a, b) = (GUID::from_bytes([1; 16]), GUID::from_bytes([2; 16]));
        assert_eq!(g.record(a, 1), 0);
        assert_eq!(g.record(a, 2), 0);
        assert_eq!(g.record(a, 5), 2);
        assert_eq!(g.record(b, 9), 0, "writers are counted apart");
        assert_eq!(g.record(a, 4), 0, "late ones are no gap");
        assert_eq!(g.record(a, 6), 0, "and do not move the mark back");
    }

    #[test]
    fn the_rate_limit_lets_one_line_through_per_interval() {
        let mut r = RateLimit::new(Duration::from_secs(5));
        let t = Instant::now();
        assert_eq!(r.allow(t), Some(0));
        for k in 1..=30 {
            assert_eq!(r.allow(t + Duration::from_millis(100 * k)), None);
        }
        assert_eq!(r.allow(t + Duration::from_secs(6)), Some(30));
        assert_eq!(r.allow(t + Duration::from_secs(7)), None);
    }
}
