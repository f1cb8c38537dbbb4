//! Bounded time series: what the dashboard keeps of the past is a fixed
//! number of points, so that its memory stays flat over a day.

use std::collections::{BTreeMap, VecDeque};

/// Points kept of every per-tick series: two hours of 30-s ticks.
pub const SERIES_POINTS: usize = 240;

/// Points kept of the transfers per upper step: a day of 10-min steps.
pub const STEP_POINTS: usize = 144;

/// One point of the per-tick series, at a tick whose fleet view was
/// complete.
#[derive(Debug, Clone, PartialEq)]
pub struct TickPoint {
    /// The tick.
    pub tick: u64,
    /// Answer rate over the sliding hour (none yet: no request resolved).
    pub answer_rate: Option<f64>,
    /// Mean wait over the sliding hour, seconds.
    pub mean_wait_s: Option<f64>,
    /// Empty (idle or relocating) vehicles per region.
    pub empty_per_region: Vec<u32>,
    /// The refusals each node had told by then (its total).
    pub rejected: BTreeMap<String, u64>,
}

/// A first-in first-out buffer of at most `capacity` items.
#[derive(Debug, Clone)]
pub struct Ring<T> {
    items: VecDeque<T>,
    capacity: usize,
}

impl<T> Ring<T> {
    /// An empty buffer of `capacity` (at least 1) items.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            items: VecDeque::with_capacity(capacity),
            capacity,
        }
    }

    /// Appends `item`, dropping the oldest when full.
    pub fn push(&mut self, item: T) {
        if self.items.len() == self.capacity {
            self.items.pop_front();
        }
        self.items.push_back(item);
    }

    /// The items, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &T> {
        self.items.iter()
    }

    /// The newest item.
    pub fn last(&self) -> Option<&T> {
        self.items.back()
    }

    /// How many items are held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Forgets every item.
    pub fn clear(&mut self) {
        self.items.clear();
    }
}

/// What one tick's request events resolved.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Bucket {
    tick: u64,
    matched: u64,
    cancelled: u64,
    picked_up: u64,
    wait_sum_s: f64,
}

/// The requests resolved over a sliding window of ticks (an hour): the
/// answer rate (matched over matched plus cancelled) and the mean wait of
/// the pickups in it.
#[derive(Debug, Clone)]
pub struct RequestWindow {
    buckets: VecDeque<Bucket>,
    window_ticks: u64,
}

impl RequestWindow {
    /// A window of `window_ticks` (at least 1) ticks.
    pub fn new(window_ticks: u64) -> Self {
        Self {
            buckets: VecDeque::new(),
            window_ticks: window_ticks.max(1),
        }
    }

    /// Whether the events of `tick` were taken already (a fleet may
    /// publish a tick's events again, for a node that came back).
    pub fn has(&self, tick: u64) -> bool {
        self.buckets.iter().any(|b| b.tick == tick)
    }

    /// Takes one tick's resolutions: `matched` and `cancelled` requests,
    /// and the waits of the pickups (seconds). Ticks older than the window
    /// (behind its newest) are ignored; the window then slides.
    pub fn add(&mut self, tick: u64, matched: u64, cancelled: u64, waits_s: &[f64]) {
        let newest = self.buckets.back().map_or(tick, |b| b.tick.max(tick));
        if tick + self.window_ticks <= newest || self.has(tick) {
            return;
        }
        let bucket = Bucket {
            tick,
            matched,
            cancelled,
            picked_up: waits_s.len() as u64,
            wait_sum_s: waits_s.iter().sum(),
        };
        let at = self.buckets.partition_point(|b| b.tick < tick);
        self.buckets.insert(at, bucket);
        while self
            .buckets
            .front()
            .is_some_and(|b| b.tick + self.window_ticks <= newest)
        {
            self.buckets.pop_front();
        }
    }

    /// Matched over matched plus cancelled, in the window.
    pub fn answer_rate(&self) -> Option<f64> {
        let matched: u64 = self.buckets.iter().map(|b| b.matched).sum();
        let cancelled: u64 = self.buckets.iter().map(|b| b.cancelled).sum();
        let resolved = matched + cancelled;
        (resolved > 0).then(|| matched as f64 / resolved as f64)
    }

    /// The mean wait of the pickups in the window, seconds.
    pub fn mean_wait_s(&self) -> Option<f64> {
        let picked: u64 = self.buckets.iter().map(|b| b.picked_up).sum();
        let sum: f64 = self.buckets.iter().map(|b| b.wait_sum_s).sum();
        (picked > 0).then(|| sum / picked as f64)
    }

    /// Ticks held (at most the window's).
    pub fn len(&self) -> usize {
        self.buckets.len()
    }

    /// Whether no tick is held.
    pub fn is_empty(&self) -> bool {
        self.buckets.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ring_keeps_the_newest_items_only() {
        let mut ring = Ring::new(3);
        for i in 0..10 {
            ring.push(i);
        }
        assert_eq!(ring.iter().copied().collect::<Vec<_>>(), vec![7, 8, 9]);
        assert_eq!(ring.last(), Some(&9));
    }

    #[test]
    fn the_request_window_slides_and_takes_a_tick_once() {
        let mut window = RequestWindow::new(4);
        assert_eq!(window.answer_rate(), None);
        window.add(1, 3, 1, &[60.0]);
        window.add(2, 1, 0, &[30.0, 90.0]);
        // Repeated: ignored.
        window.add(2, 100, 100, &[]);
        assert_eq!(window.answer_rate(), Some(4.0 / 5.0));
        assert_eq!(window.mean_wait_s(), Some(60.0));
        // Tick 5 pushes tick 1 out of a 4-tick window (ticks 2..=5 remain).
        window.add(5, 0, 1, &[]);
        assert_eq!(window.len(), 2);
        assert_eq!(window.answer_rate(), Some(0.5));
        // Too old to count now.
        window.add(1, 50, 0, &[]);
        assert_eq!(window.answer_rate(), Some(0.5));
        // However long the run, at most the window's ticks are held.
        for tick in 6..10_000 {
            window.add(tick, 1, 0, &[10.0]);
        }
        assert!(window.len() <= 4);
        assert_eq!(window.mean_wait_s(), Some(10.0));
    }
}
