//! The frame's stages, in order, with the names their times carry in `timings_ms`: the one
//! list both executors ([`super::cpu`], [`super::gpu`]) follow.

use std::time::Instant;

/// One stage of a frame, in the order the executors run them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Table plane, heights above it, the garment mask.
    HeightMap,
    /// The weighted least-squares B-spline fit and its derivative maps.
    BsplineSurface,
    /// Principal curvatures.
    Curvature,
    /// Shape index and its nine classes.
    ShapeIndex,
    /// The classes' majority filter and the SI histogram.
    MajorityFilter,
    /// LBP histograms on the height pyramid.
    Lbp,
    /// The FINDDD baseline's descriptors (only when asked for; the time is taken either way).
    Finddd,
    /// k2 of the coarser surface fits on the ridge candidates.
    RidgeLevels,
    /// Strong ridges across the levels, thinned.
    Ridges,
    /// Zero crossings of the Laplacian, thinned.
    Contours,
    /// Nearest contour of every ridge pixel and the TSD histogram.
    Tsd,
    /// BSP patches at the ridge pixels.
    Bsp,
}

/// Every stage, in order.
pub const STAGES: [Stage; 12] = [
    Stage::HeightMap,
    Stage::BsplineSurface,
    Stage::Curvature,
    Stage::ShapeIndex,
    Stage::MajorityFilter,
    Stage::Lbp,
    Stage::Finddd,
    Stage::RidgeLevels,
    Stage::Ridges,
    Stage::Contours,
    Stage::Tsd,
    Stage::Bsp,
];

impl Stage {
    /// The stage's key in `timings_ms`.
    pub const fn name(self) -> &'static str {
        match self {
            Stage::HeightMap => "height_map",
            Stage::BsplineSurface => "bspline_surface",
            Stage::Curvature => "curvature",
            Stage::ShapeIndex => "shape_index",
            Stage::MajorityFilter => "majority_filter",
            Stage::Lbp => "lbp",
            Stage::Finddd => "finddd",
            Stage::RidgeLevels => "ridge_levels",
            Stage::Ridges => "ridges",
            Stage::Contours => "contours",
            Stage::Tsd => "tsd",
            Stage::Bsp => "bsp",
        }
    }
}

/// Named laps of a wall clock, for any sequence of steps (the sorting's scene uses its own).
pub(crate) struct Timer {
    last: Instant,
    pub(crate) log: Vec<(&'static str, f64)>,
}

impl Timer {
    pub(crate) fn new() -> Self {
        Timer { last: Instant::now(), log: Vec::new() }
    }

    /// Milliseconds since the previous lap (or the start), logged under `step`.
    pub(crate) fn lap(&mut self, step: &'static str) {
        let now = Instant::now();
        self.log.push((step, (now - self.last).as_secs_f64() * 1e3));
        self.last = now;
    }
}

/// The laps of one frame: each stage in [`STAGES`] order, every one of them, checked.
pub(crate) struct StageTimer {
    timer: Timer,
}

impl StageTimer {
    pub(crate) fn new() -> Self {
        StageTimer { timer: Timer::new() }
    }

    /// The time since the previous stage, under `stage`, which must be the next in order.
    pub(crate) fn lap(&mut self, stage: Stage) {
        self.lap_together(&[stage]);
    }

    /// Stages that ran in one device submission, so the host sees them end together: the
    /// submission's time goes under the first, and the others read 0 (docs/cli.md).
    pub(crate) fn lap_together(&mut self, stages: &[Stage]) {
        for (i, &stage) in stages.iter().enumerate() {
            let next = STAGES.get(self.timer.log.len());
            assert_eq!(next, Some(&stage), "stage {stage:?} out of order");
            match i {
                0 => self.timer.lap(stage.name()),
                _ => self.timer.log.push((stage.name(), 0.0)),
            }
        }
    }

    /// The `(stage, ms)` log, once every stage has its lap.
    pub(crate) fn finish(self) -> Vec<(&'static str, f64)> {
        assert_eq!(self.timer.log.len(), STAGES.len(), "a stage has no lap");
        self.timer.log
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_names_are_distinct_snake_case_and_in_order() {
        let names: Vec<_> = STAGES.iter().map(|s| s.name()).collect();
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), STAGES.len());
        assert!(names.iter().all(|n| n.chars().all(|c| c.is_ascii_lowercase() || c == '_')));
        assert_eq!(names[0], "height_map");
        assert_eq!(names[11], "bsp");
    }

    #[test]
    fn stages_run_together_share_one_time_and_keep_their_keys() {
        let mut t = StageTimer::new();
        t.lap(Stage::HeightMap);
        t.lap(Stage::BsplineSurface);
        std::thread::sleep(std::time::Duration::from_millis(2));
        t.lap_together(&[Stage::Curvature, Stage::ShapeIndex, Stage::MajorityFilter]);
        for s in &STAGES[5..] {
            t.lap(*s);
        }
        let log = t.finish();
        let keys: Vec<_> = log.iter().map(|(k, _)| *k).collect();
        assert_eq!(keys, STAGES.map(Stage::name));
        assert!(log[2].1 >= 2.0, "the shared time is under the first stage: {}", log[2].1);
        assert_eq!((log[3].1, log[4].1), (0.0, 0.0));
    }

    #[test]
    #[should_panic(expected = "out of order")]
    fn a_stage_out_of_order_is_caught() {
        let mut t = StageTimer::new();
        t.lap(Stage::BsplineSurface);
    }

    #[test]
    #[should_panic(expected = "a stage has no lap")]
    fn a_skipped_stage_is_caught() {
        let mut t = StageTimer::new();
        t.lap(Stage::HeightMap);
        t.finish();
    }
}
