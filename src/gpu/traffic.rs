//! What the engine sends to and reads from its device: dispatches, submissions, host round
//! trips (a wait for the device) and bytes each way. A frame's profile is the difference of
//! two snapshots ([`GpuTraffic::since`]); exact when one frame at a time uses the engine (the
//! `features` command), a sum of the overlapping frames when threads share it (the server).

use std::sync::atomic::{AtomicU64, Ordering};

/// Counts since the engine was opened.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct GpuTraffic {
    /// Compute dispatches recorded.
    pub dispatches: u64,
    /// Command buffers submitted.
    pub submissions: u64,
    /// Times the host waited for the device (to read results back).
    pub round_trips: u64,
    /// Bytes written from the host: uploads and uniform parameter blocks.
    pub bytes_uploaded: u64,
    /// Bytes copied back to the host.
    pub bytes_read_back: u64,
}

impl GpuTraffic {
    /// The traffic between an `earlier` snapshot and this one.
    ///
    /// ```
    /// use clothsort::gpu::GpuTraffic;
    /// let a = GpuTraffic { dispatches: 3, bytes_uploaded: 100, ..Default::default() };
    /// let b = GpuTraffic { dispatches: 10, bytes_uploaded: 164, round_trips: 2, ..a };
    /// let d = b.since(&a);
    /// assert_eq!((d.dispatches, d.bytes_uploaded, d.round_trips), (7, 64, 2));
    /// ```
    pub fn since(&self, earlier: &GpuTraffic) -> GpuTraffic {
        GpuTraffic {
            dispatches: self.dispatches - earlier.dispatches,
            submissions: self.submissions - earlier.submissions,
            round_trips: self.round_trips - earlier.round_trips,
            bytes_uploaded: self.bytes_uploaded - earlier.bytes_uploaded,
            bytes_read_back: self.bytes_read_back - earlier.bytes_read_back,
        }
    }
}

/// The engine's running counters.
#[derive(Debug, Default)]
pub(crate) struct TrafficCounters {
    dispatches: AtomicU64,
    submissions: AtomicU64,
    round_trips: AtomicU64,
    bytes_uploaded: AtomicU64,
    bytes_read_back: AtomicU64,
}

impl TrafficCounters {
    pub(crate) fn dispatch(&self) {
        self.dispatches.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn submission(&self) {
        self.submissions.fetch_add(1, Ordering::Relaxed);
    }

    pub(crate) fn upload(&self, bytes: usize) {
        self.bytes_uploaded.fetch_add(bytes as u64, Ordering::Relaxed);
    }

    /// One wait for the device that brings `bytes` back.
    pub(crate) fn round_trip(&self, bytes: u64) {
        self.round_trips.fetch_add(1, Ordering::Relaxed);
        self.bytes_read_back.fetch_add(bytes, Ordering::Relaxed);
    }

    pub(crate) fn snapshot(&self) -> GpuTraffic {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        GpuTraffic {
            dispatches: get(&self.dispatches),
            submissions: get(&self.submissions),
            round_trips: get(&self.round_trips),
            bytes_uploaded: get(&self.bytes_uploaded),
            bytes_read_back: get(&self.bytes_read_back),
        }
    }
}
