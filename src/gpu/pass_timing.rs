//! Device time of every compute pass, from timestamp queries, summed per recording (a stage
//! such as "height_map" or "bsp"). Off unless asked for ([`GpuEngine::set_pass_timing`]) and
//! only on adapters with `TIMESTAMP_QUERY`: each pass then writes a timestamp when it starts
//! and one when it ends, and the recording resolves them into a buffer that is read when the
//! times are asked for ([`GpuEngine::pass_times`]), not at the frame's own waits, so timing
//! adds no round trip to the frame and its traffic counts stay those of an untimed frame.
//!
//! [`GpuEngine::set_pass_timing`]: super::GpuEngine::set_pass_timing
//! [`GpuEngine::pass_times`]: super::GpuEngine::pass_times

use super::buffers::DeviceBuffer;
use std::collections::BTreeMap;

/// Passes one query set holds (two timestamps each); a recording with more takes another set.
pub(crate) const PASSES_PER_SET: u32 = 64;

/// The device time of one recording label's passes.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PassTime {
    /// Compute passes (one per dispatch).
    pub passes: u64,
    /// Their device time, start of each pass to its end, summed (milliseconds).
    pub device_ms: f64,
}

/// Pass times by recording label, since the engine started timing.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
#[serde(transparent)]
pub struct GpuPassTimes {
    pub by_label: BTreeMap<&'static str, PassTime>,
}

impl GpuPassTimes {
    /// The passes timed between an `earlier` snapshot and this one (labels without new
    /// passes are left out).
    ///
    /// ```
    /// use clothsort::gpu::{GpuPassTimes, PassTime};
    /// let mut a = GpuPassTimes::default();
    /// a.by_label.insert("bsp", PassTime { passes: 2, device_ms: 1.5 });
    /// let mut b = a.clone();
    /// b.by_label.insert("bsp", PassTime { passes: 5, device_ms: 4.0 });
    /// b.by_label.insert("lbp", PassTime { passes: 1, device_ms: 0.25 });
    /// let d = b.since(&a);
    /// assert_eq!(d.by_label["bsp"], PassTime { passes: 3, device_ms: 2.5 });
    /// assert_eq!(d.by_label["lbp"].passes, 1);
    /// assert_eq!(b.since(&b).by_label.len(), 0);
    /// ```
    pub fn since(&self, earlier: &GpuPassTimes) -> GpuPassTimes {
        let by_label = self
            .by_label
            .iter()
            .filter_map(|(&label, now)| {
                let before = earlier.by_label.get(label).copied().unwrap_or_default();
                let passes = now.passes - before.passes;
                let device_ms = now.device_ms - before.device_ms;
                (passes > 0).then_some((label, PassTime { passes, device_ms }))
            })
            .collect();
        GpuPassTimes { by_label }
    }

    /// Device time of every pass (milliseconds).
    pub fn total_ms(&self) -> f64 {
        self.by_label.values().map(|t| t.device_ms).sum()
    }

    pub(crate) fn add(&mut self, label: &'static str, time: PassTime) {
        let entry = self.by_label.entry(label).or_default();
        entry.passes += time.passes;
        entry.device_ms += time.device_ms;
    }
}

/// The resolved timestamps of one submitted recording, still on the device.
pub(crate) struct PendingPasses {
    pub(crate) label: &'static str,
    pub(crate) passes: u32,
    /// Mappable copies of the resolved query sets, in pass order.
    pub(crate) staging: Vec<DeviceBuffer>,
}

/// The time of `passes` passes from their timestamps (begin, end, begin, end, ... as the
/// device's little-endian u64 ticks) and the tick length in nanoseconds. A pass whose end
/// reads before its start (a counter that wrapped or was reset) counts as 0.
pub(crate) fn pass_time(ticks: &[u8], passes: u32, period_ns: f32) -> PassTime {
    let stamps: Vec<u64> =
        ticks.chunks_exact(8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes"))).collect();
    let ticks: u64 = stamps
        .chunks_exact(2)
        .take(passes as usize)
        .map(|pair| pair[1].saturating_sub(pair[0]))
        .sum();
    PassTime { passes: u64::from(passes), device_ms: ticks as f64 * f64::from(period_ns) * 1e-6 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(stamps: &[u64]) -> Vec<u8> {
        stamps.iter().flat_map(|s| s.to_le_bytes()).collect()
    }

    #[test]
    fn pass_time_sums_each_pass_from_its_start_to_its_end() {
        // 1 000 and 500 ticks at 2 ns: 3 000 ns = 0.003 ms.
        let t = pass_time(&bytes(&[10, 1010, 2000, 2500]), 2, 2.0);
        assert_eq!(t.passes, 2);
        assert!((t.device_ms - 0.003).abs() < 1e-12, "{}", t.device_ms);
        // An end before its start counts 0; stamps past `passes` (a partly used set) are
        // ignored.
        let t = pass_time(&bytes(&[500, 100, 0, 40, 7, 9_999_999]), 2, 1.0);
        assert!((t.device_ms - 40e-6).abs() < 1e-15, "{}", t.device_ms);
    }
}
