//! Axis scaling and tick labels for the charts.

use super::bad;
use crate::error::Result;

/// A data-to-pixel mapping of one axis: `lo..hi` (after the log if any) onto `p0..p1`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub p0: f64,
    pub p1: f64,
    pub log2: bool,
}

impl Axis {
    pub fn px(&self, v: f64) -> f64 {
        let t = if self.log2 { v.log2() } else { v };
        self.p0 + (t - self.lo) / (self.hi - self.lo) * (self.p1 - self.p0)
    }
}

/// lo..hi, widened to +-5 % around the value when it is (nearly) empty; an error if the
/// values are too far apart for f64.
pub(crate) fn span(lo: f64, hi: f64, what: &str) -> Result<(f64, f64)> {
    let mag = lo.abs().max(hi.abs());
    let (lo, hi) = if hi - lo > mag * 1e-9 {
        (lo, hi)
    } else {
        let (mid, half) = ((lo + hi) / 2.0, if mag > 1e-200 { mag * 0.05 } else { 1.0 });
        (mid - half, mid + half)
    };
    if (hi - lo).is_finite() && (hi - lo) * 1.5 < f64::MAX {
        Ok((lo, hi))
    } else {
        Err(bad(format!("the {what} values span too wide a range to plot")))
    }
}

/// Round tick values (1, 2, 2.5 or 5 times a power of ten) whose first and last tick
/// enclose lo..hi: returns (first, step, count). Of the steps giving 3..=`max_count` ticks
/// it takes the one that wastes the least axis, with about 6 ticks breaking ties.
pub(crate) fn nice_ticks(lo: f64, hi: f64, max_count: usize) -> (f64, f64, usize) {
    let max_count = max_count.max(3);
    let target = max_count.min(6) as f64;
    let mag = 10f64.powf(((hi - lo) / target).log10().floor());
    let mut best: Option<(f64, f64, f64, usize)> = None;
    for e in [0.1, 1.0, 10.0, 100.0] {
        for m in [1.0, 2.0, 2.5, 5.0] {
            let step = m * e * mag;
            let (k0, k1) = ((lo / step).floor(), (hi / step).ceil());
            let n = ((k1 - k0) as usize).saturating_add(1);
            let score = (k1 - k0) * step / (hi - lo) + 0.05 * (n as f64 - target).abs();
            if (3..=max_count).contains(&n) && best.is_none_or(|b| score < b.0) {
                best = Some((score, k0 * step, step, n));
            }
        }
    }
    best.map_or_else(
        || ((lo / (hi - lo)).floor() * (hi - lo), hi - lo, 3),
        |(_, first, step, n)| (first, step, n),
    )
}

/// Tick label with as many decimals as `step` needs; scientific for extreme magnitudes.
pub(crate) fn tick_label(v: f64, step: f64) -> String {
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    if v != 0.0 && (v.abs() >= 1e7 || v.abs() < 1e-4) {
        return sig_label(v, 4);
    }
    let decimals = (0..12)
        .find(|&d| {
            ((step * 10f64.powi(d)).round() - step * 10f64.powi(d)).abs()
                < 1e-6 * step * 10f64.powi(d)
        })
        .unwrap_or(12);
    format!("{v:.*}", decimals as usize)
}

/// `v` with at most `sig` significant digits, trailing zeros dropped.
pub(crate) fn sig_label(v: f64, sig: i32) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let e = v.abs().log10().floor() as i32;
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if (-4..7).contains(&e) {
        trim(format!("{v:.*}", (sig - 1 - e).max(0) as usize))
    } else {
        let s = format!("{v:.*e}", (sig - 1) as usize);
        let (m, x) = s.split_once('e').unwrap_or((&s, "0"));
        format!("{}e{x}", trim(m.to_string()))
    }
}
