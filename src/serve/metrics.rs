//! Counters for `GET /metrics`, in the Prometheus text exposition format (version 0.0.4).
//!
//! Few enough series to write by hand: requests by endpoint, error answers by kind, a
//! latency histogram by endpoint, and the queue's gauges and counters.

use super::queue::QueueStats;
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

/// The routes the metrics tell apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endpoint {
    Classify,
    SortScene,
    Health,
    Metrics,
    /// Any other path (answered 404).
    Other,
}

impl Endpoint {
    /// Every endpoint, in the order the metrics list them.
    pub const ALL: [Endpoint; 5] = [
        Endpoint::Classify,
        Endpoint::SortScene,
        Endpoint::Health,
        Endpoint::Metrics,
        Endpoint::Other,
    ];

    /// The endpoint of a request path.
    pub fn of_path(path: &str) -> Endpoint {
        match path {
            "/v1/classify" => Endpoint::Classify,
            "/v1/sort-scene" => Endpoint::SortScene,
            "/v1/health" => Endpoint::Health,
            "/metrics" => Endpoint::Metrics,
            _ => Endpoint::Other,
        }
    }

    /// Its `endpoint` label.
    pub fn label(self) -> &'static str {
        match self {
            Endpoint::Classify => "classify",
            Endpoint::SortScene => "sort_scene",
            Endpoint::Health => "health",
            Endpoint::Metrics => "metrics",
            Endpoint::Other => "other",
        }
    }
}

/// The error kinds listed even when none happened, so dashboards see zeros.
pub const ERROR_KINDS: [&str; 14] = [
    "decoding",
    "unsupported",
    "limits",
    "parameter",
    "input",
    "io",
    "body",
    "too_large",
    "queue_full",
    "deadline",
    "panic",
    "shutting_down",
    "not_found",
    "method",
];

/// Upper bounds of the latency buckets (seconds).
pub const LATENCY_BUCKETS_S: [f64; 12] =
    [0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0];

#[derive(Default, Clone)]
struct Histogram {
    /// Observations at or below each bound (not cumulative; summed when rendered).
    buckets: [u64; LATENCY_BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

/// Every counter of the server.
#[derive(Default)]
pub struct Metrics {
    requests: [AtomicU64; Endpoint::ALL.len()],
    errors: [AtomicU64; ERROR_KINDS.len()],
    latency: Mutex<[Histogram; Endpoint::ALL.len()]>,
}

impl Metrics {
    /// Counts one answered request: its endpoint, how long it took, its error kind if any.
    pub fn observe(&self, endpoint: Endpoint, took: Duration, error: Option<&str>) {
        let e = endpoint as usize;
        self.requests[e].fetch_add(1, Ordering::Relaxed);
        if let Some(kind) = error {
            // A kind outside the list would be a bug; it is still counted, as "io".
            let k = ERROR_KINDS.iter().position(|&known| known == kind).unwrap_or(5);
            self.errors[k].fetch_add(1, Ordering::Relaxed);
        }
        let s = took.as_secs_f64();
        let mut latency = self.latency.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let h = &mut latency[e];
        if let Some(b) = LATENCY_BUCKETS_S.iter().position(|&bound| s <= bound) {
            h.buckets[b] += 1;
        }
        h.count += 1;
        h.sum_s += s;
    }

    /// Requests answered so far on `endpoint`.
    pub fn requests(&self, endpoint: Endpoint) -> u64 {
        self.requests[endpoint as usize].load(Ordering::Relaxed)
    }

    /// The whole exposition text.
    pub fn render(
        &self,
        queue: &QueueStats,
        capacity: usize,
        workers: usize,
        uptime: Duration,
    ) -> String {
        let mut out = String::new();
        out.push_str(
            "# HELP clothsort_requests_total HTTP requests answered, by endpoint.\n\
             # TYPE clothsort_requests_total counter\n",
        );
        for e in Endpoint::ALL {
            let n = self.requests(e);
            let _ = writeln!(out, "clothsort_requests_total{{endpoint=\"{}\"}} {n}", e.label());
        }
        out.push_str("# HELP clothsort_errors_total Error answers, by kind.\n# TYPE clothsort_errors_total counter\n");
        for (kind, n) in ERROR_KINDS.iter().zip(&self.errors) {
            let _ = writeln!(
                out,
                "clothsort_errors_total{{kind=\"{kind}\"}} {}",
                n.load(Ordering::Relaxed)
            );
        }
        out.push_str(
            "# HELP clothsort_request_duration_seconds Time from request to answer, by endpoint.\n\
             # TYPE clothsort_request_duration_seconds histogram\n",
        );
        let latency =
            self.latency.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
        for (e, h) in Endpoint::ALL.iter().zip(latency.iter()) {
            let label = e.label();
            let mut cumulative = 0;
            for (bound, n) in LATENCY_BUCKETS_S.iter().zip(h.buckets) {
                cumulative += n;
                let _ = writeln!(
                    out,
                    "clothsort_request_duration_seconds_bucket{{endpoint=\"{label}\",le=\"{bound}\"}} {cumulative}"
                );
            }
            let _ = writeln!(
                out,
                "clothsort_request_duration_seconds_bucket{{endpoint=\"{label}\",le=\"+Inf\"}} {}\n\
                 clothsort_request_duration_seconds_sum{{endpoint=\"{label}\"}} {}\n\
                 clothsort_request_duration_seconds_count{{endpoint=\"{label}\"}} {}",
                h.count, h.sum_s, h.count
            );
        }
        let load = |a: &std::sync::atomic::AtomicUsize| a.load(Ordering::SeqCst);
        let gauges = [
            ("queue_depth", "gauge", "Jobs waiting for a worker.", load(&queue.waiting) as u64),
            ("queue_capacity", "gauge", "Queue slots (--queue).", capacity as u64),
            ("jobs_running", "gauge", "Jobs a worker is running.", load(&queue.running) as u64),
            ("workers", "gauge", "Worker threads.", workers as u64),
            (
                "jobs_completed_total",
                "counter",
                "Jobs run to the end.",
                queue.completed.load(Ordering::Relaxed),
            ),
            (
                "jobs_abandoned_total",
                "counter",
                "Jobs skipped because their caller stopped waiting.",
                queue.abandoned.load(Ordering::Relaxed),
            ),
            (
                "jobs_panicked_total",
                "counter",
                "Jobs that panicked (answered 500).",
                queue.panicked.load(Ordering::Relaxed),
            ),
        ];
        for (name, kind, help, value) in gauges {
            let _ = writeln!(out, "# HELP clothsort_{name} {help}\n# TYPE clothsort_{name} {kind}\nclothsort_{name} {value}");
        }
        let _ = writeln!(
            out,
            "# HELP clothsort_uptime_seconds Seconds since the server started.\n\
             # TYPE clothsort_uptime_seconds gauge\nclothsort_uptime_seconds {}",
            uptime.as_secs_f64()
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value of the sample line `series` (name with labels, exactly as written).
    fn sample(text: &str, series: &str) -> f64 {
        let line = text
            .lines()
            .find(|l| l.strip_prefix(series).is_some_and(|rest| rest.starts_with(' ')))
            .unwrap_or_else(|| panic!("no {series} in\n{text}"));
        line[series.len() + 1..].parse().unwrap()
    }

    #[test]
    fn the_text_format_is_well_formed_and_counts_what_was_observed() {
        let m = Metrics::default();
        m.observe(Endpoint::Classify, Duration::from_millis(3), None);
        m.observe(Endpoint::Classify, Duration::from_millis(70), Some("input"));
        m.observe(Endpoint::Classify, Duration::from_secs(60), Some("deadline"));
        m.observe(Endpoint::Health, Duration::from_micros(50), None);
        let q = QueueStats::default();
        q.waiting.store(2, Ordering::SeqCst);
        let text = m.render(&q, 8, 2, Duration::from_secs(5));
        assert_eq!(sample(&text, "clothsort_requests_total{endpoint=\"classify\"}"), 3.0);
        assert_eq!(sample(&text, "clothsort_requests_total{endpoint=\"health\"}"), 1.0);
        assert_eq!(sample(&text, "clothsort_errors_total{kind=\"input\"}"), 1.0);
        assert_eq!(sample(&text, "clothsort_errors_total{kind=\"queue_full\"}"), 0.0);
        let bucket = |le: &str| {
            sample(&text, &format!("clothsort_request_duration_seconds_bucket{{endpoint=\"classify\",le=\"{le}\"}}"))
        };
        // Cumulative: 3 ms in the first bucket, 70 ms by 0.1 s, 60 s only in +Inf.
        assert_eq!(
            [bucket("0.005"), bucket("0.05"), bucket("0.1"), bucket("30"), bucket("+Inf")],
            [1.0, 1.0, 2.0, 2.0, 3.0]
        );
        let sum = sample(&text, "clothsort_request_duration_seconds_sum{endpoint=\"classify\"}");
        assert!((sum - 60.073).abs() < 1e-9, "{sum}");
        assert_eq!(
            sample(&text, "clothsort_request_duration_seconds_count{endpoint=\"classify\"}"),
            3.0
        );
        assert_eq!(sample(&text, "clothsort_queue_depth"), 2.0);
        assert_eq!(sample(&text, "clothsort_queue_capacity"), 8.0);
        // Every sample belongs to a family declared just before with HELP and TYPE.
        let mut declared = Vec::new();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("# TYPE ") {
                let (name, kind) = rest.split_once(' ').unwrap();
                assert!(["counter", "gauge", "histogram"].contains(&kind), "{line}");
                declared.push(name.to_string());
            } else if !line.starts_with("# HELP ") {
                let name = line.split(['{', ' ']).next().unwrap();
                let family = declared.last().expect("a TYPE line first");
                let base = name
                    .trim_end_matches("_bucket")
                    .trim_end_matches("_sum")
                    .trim_end_matches("_count");
                assert!(name == family || base == family, "{line} after TYPE {family}");
                let value = line.rsplit(' ').next().unwrap();
                assert!(value.parse::<f64>().is_ok(), "{line}");
            }
        }
        assert_eq!(declared.iter().collect::<std::collections::HashSet<_>>().len(), declared.len());
    }

    #[test]
    fn paths_map_to_endpoints() {
        assert_eq!(Endpoint::of_path("/v1/classify"), Endpoint::Classify);
        assert_eq!(Endpoint::of_path("/metrics"), Endpoint::Metrics);
        assert_eq!(Endpoint::of_path("/v1/classify/x"), Endpoint::Other);
    }
}
