//! One sorting frame: pile, segments, target, category and grasps ([`sort_scene`]).

use crate::dataset::FrameRecord;
use crate::error::{Error, Result};
use crate::features::Timer;
use crate::params::CheckedParams;
use crate::recogniser::Recogniser;
use kernels_ref::components::{remove_small_components, Connectivity};
use kernels_ref::grasp::{camera_point, grasp_candidates, surface_normal_camera, GraspParams};
use kernels_ref::grid::{Grid, Mask};
use kernels_ref::height_map::table_plane;
use kernels_ref::plane::{height_above_plane, Intrinsics};
use kernels_ref::segmentation::{occlusion, segment_pile, target, OcclusionParams, SegmentParams};
use serde::{Deserialize, Serialize};

/// The frame width that [`SortParams::segmentation`]'s pixel counts are given for: a frame
/// `w` px wide segments with them scaled by `w / 640` ([`SegmentParams::scaled`]), so one
/// setting behaves alike on a 320x240 preview and a 1632x2464 stereo frame.
pub const REFERENCE_WIDTH: f64 = 640.0;

/// Parameters of the sorting perception beside the recognition pipeline's own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SortParams {
    /// Felzenszwalb-Huttenlocher, in pixels of a [`REFERENCE_WIDTH`] px wide frame.
    pub segmentation: SegmentParams,
    pub occlusion: OcclusionParams,
    pub grasp: GraspParams,
    /// Pile components smaller than this many pixels are sensor noise, not garments.
    pub min_pile_area: usize,
    /// How many ranked grasps a result keeps.
    pub max_grasps: usize,
    /// Radius (px) of the plane fitted around a grasp point for its approach direction.
    pub normal_radius_px: usize,
}

impl Default for SortParams {
    fn default() -> Self {
        SortParams {
            segmentation: SegmentParams::default(),
            occlusion: OcclusionParams::default(),
            grasp: GraspParams::default(),
            min_pile_area: 200,
            max_grasps: 10,
            normal_radius_px: 3,
        }
    }
}

impl SortParams {
    /// Validates every part once.
    pub fn check(&self) -> Result<()> {
        self.segmentation.validate().map_err(|e| Error::parameter(format!("segmentation: {e}")))?;
        self.occlusion.validate().map_err(|e| Error::parameter(format!("occlusion: {e}")))?;
        self.grasp.validate().map_err(|e| Error::parameter(format!("grasp: {e}")))?;
        if self.max_grasps == 0 {
            return Err(Error::parameter("max_grasps must be at least 1"));
        }
        Ok(())
    }
}

/// What [`sort_scene`] looks at: a depth frame (mm, NaN = no reading) and, optionally, the
/// table's area in the image (pixels outside it are ignored).
pub struct SceneInput<'a> {
    pub depth: &'a Grid<f32>,
    pub table_area: Option<&'a Mask>,
}

/// One segment of the pile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SegmentInfo {
    pub id: u32,
    pub area: usize,
    /// `[x0, y0, x1, y1]`, inclusive.
    pub bbox: [usize; 4],
    pub mean_height_mm: f64,
    /// No other segment covers it.
    pub on_top: bool,
}

/// A ranked grasp on the target.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Grasp {
    /// The ridge pixel `[x, y]`: where the gripper closes.
    pub pixel: [usize; 2],
    /// The wrinkle's two contour pixels either side.
    pub contours: [[usize; 2]; 2],
    pub width_mm: f64,
    pub height_mm: f64,
    /// Width over height: lower is a taller, narrower fold (ranked first).
    pub flatness: f64,
    /// Camera coordinates of the ridge point (mm).
    pub camera_mm: Option<[f64; 3]>,
    /// Unit direction the gripper moves along to reach it (minus the surface normal).
    pub approach: Option<[f64; 3]>,
}

/// Everything one frame gives the robot.
#[derive(Clone, Debug, Serialize)]
pub struct SceneResult {
    pub width: usize,
    pub height: usize,
    pub segments: Vec<SegmentInfo>,
    /// The segment to pick: the largest one on top; `None` on an empty table.
    pub target: Option<u32>,
    pub category: Option<String>,
    /// Every label's score, in the model's label order.
    pub scores: Vec<(String, f64)>,
    pub grasps: Vec<Grasp>,
    /// Where the recognition stages ran: "cpu" or "gpu".
    pub backend: &'static str,
    /// (stage, milliseconds), in order; the last is "total".
    pub timings_ms: Vec<(String, f64)>,
    /// Segment id per pixel (0 = not pile), for the visualisation and the simulation.
    #[serde(skip)]
    pub labels: Grid<u32>,
    /// The target's ridge and wrinkle-contour pixels, as the pipeline found them (all false
    /// without a target), for the visualisation.
    #[serde(skip)]
    pub ridges: Mask,
    #[serde(skip)]
    pub contours: Mask,
}

impl SceneResult {
    /// The target's pixels (none when there is no target).
    pub fn target_mask(&self) -> Mask {
        let t = self.target.unwrap_or(0);
        self.labels.map(|&l| t != 0 && l == t)
    }
}

/// Segments the pile of `input`, picks the target, recognises it with `recogniser` (on its
/// backend, with the model's pipeline parameters) and finds its grasps.
///
/// An empty table is a result (no segments, no target), not an error; a target that the
/// pipeline cannot process (e.g. too small for a patch) is an error naming why.
pub fn sort_scene(
    recogniser: &Recogniser,
    params: &CheckedParams,
    sort: &SortParams,
    input: &SceneInput<'_>,
) -> Result<SceneResult> {
    crate::features::on_pool_thread(|| scene_stages(recogniser, params, sort, input))
}

fn scene_stages(
    recogniser: &Recogniser,
    params: &CheckedParams,
    sort: &SortParams,
    input: &SceneInput<'_>,
) -> Result<SceneResult> {
    let depth = input.depth;
    let (w, h) = (depth.width(), depth.height());
    if let Some(area) = input.table_area {
        if !area.same_shape(depth) {
            return Err(Error::input(format!(
                "table mask is {}x{}, the depth map {w}x{h}",
                area.width(),
                area.height()
            )));
        }
    }
    let start = std::time::Instant::now();
    let mut timer = Timer::new();
    let cam = params.camera.unwrap_or_else(|| Intrinsics::default_for(w, h));
    let inside = |x: usize, y: usize| input.table_area.is_none_or(|a| a[(x, y)]);
    // Every valid pixel inside the table area is a plane candidate: RANSAC ignores the pile.
    let candidates = Grid::from_fn(w, h, |x, y| {
        if depth[(x, y)].is_finite() && inside(x, y) {
            kernels_ref::height_map::LABEL_TABLE
        } else {
            kernels_ref::height_map::LABEL_BACKGROUND
        }
    });
    let plane = table_plane(depth, Some(&candidates), &cam, &params.height)
        .map_err(|e| Error::input(e.to_string()))?;
    let height = height_above_plane(depth, &plane.plane, &cam);
    let threshold = params.height.garment_threshold_mm as f32;
    let above = Grid::from_fn(w, h, |x, y| inside(x, y) && height[(x, y)] > threshold);
    let pile = remove_small_components(&above, sort.min_pile_area, Connectivity::Eight);
    timer.lap("table_plane");

    let pixel_mm = params.pixel_mm.unwrap_or_else(|| pile_pixel_mm(depth, &pile, &cam));
    let fh = sort.segmentation.scaled(w as f64 / REFERENCE_WIDTH);
    let segmentation = segment_pile(&height, &pile, pixel_mm, &fh).map_err(Error::input)?;
    timer.lap("segmentation");
    let order = occlusion(&segmentation, &height, &sort.occlusion).map_err(Error::input)?;
    let target_id = target(&segmentation, &order);
    timer.lap("occlusion");
    let segments = segmentation
        .segments
        .iter()
        .zip(&order.on_top)
        .map(|(s, &on_top)| SegmentInfo {
            id: s.id,
            area: s.area,
            bbox: s.bbox,
            mean_height_mm: s.mean_height_mm,
            on_top,
        })
        .collect();
    let mut result = SceneResult {
        width: w,
        height: h,
        segments,
        target: target_id,
        category: None,
        scores: Vec::new(),
        grasps: Vec::new(),
        backend: recogniser.backend().name(),
        timings_ms: Vec::new(),
        labels: segmentation.labels,
        ridges: Mask::new(w, h, false),
        contours: Mask::new(w, h, false),
    };
    if let Some(t) = target_id {
        recognise_target(recogniser, params, sort, depth, &pile, &cam, t, &mut result, &mut timer)?;
    }
    result.timings_ms = timer.log.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    result.timings_ms.push(("total".into(), start.elapsed().as_secs_f64() * 1e3));
    Ok(result)
}

/// The footprint of a pixel on the pile, as the pipeline measures it on a garment: the
/// median depth of its pixels over fx.
fn pile_pixel_mm(depth: &Grid<f32>, pile: &Mask, cam: &Intrinsics) -> f64 {
    let mut z: Vec<f32> =
        depth.data().iter().zip(pile.data()).filter(|(_, &p)| p).map(|(&z, _)| z).collect();
    if z.is_empty() {
        return 1.0; // nothing to segment: any positive size does
    }
    let mid = z.len() / 2;
    let (_, median, _) = z.select_nth_unstable_by(mid, f32::total_cmp);
    f64::from(*median) / cam.fx
}

/// Runs the recognition pipeline on target segment `t` alone and finds its grasps.
#[allow(clippy::too_many_arguments)]
fn recognise_target(
    recogniser: &Recogniser,
    params: &CheckedParams,
    sort: &SortParams,
    depth: &Grid<f32>,
    pile: &Mask,
    cam: &Intrinsics,
    t: u32,
    result: &mut SceneResult,
    timer: &mut Timer,
) -> Result<()> {
    use kernels_ref::height_map::{LABEL_BACKGROUND, LABEL_GARMENT, LABEL_TABLE};
    // The rest of the pile is neither table nor garment: the pipeline fills it from its
    // neighbours, as it fills missing depth.
    let labels = Grid::from_fn(depth.width(), depth.height(), |x, y| {
        if result.labels[(x, y)] == t {
            LABEL_GARMENT
        } else if depth[(x, y)].is_finite() && !pile[(x, y)] {
            LABEL_TABLE
        } else {
            LABEL_BACKGROUND
        }
    });
    let f = recogniser.backend().extract_features(depth, Some(&labels), params, true)?;
    timer.lap("features");
    let (category, scores) = recogniser.classify(&FrameRecord::from_features(&f, "", ""))?;
    result.category = Some(category);
    result.scores = recogniser.model().labels.iter().cloned().zip(scores).collect();
    timer.lap("classify");
    let maps = f.maps.as_ref().expect("maps were asked for");
    let region = result.target_mask();
    let candidates = grasp_candidates(
        &maps.surface,
        &f.heights.height,
        &maps.ridges,
        &maps.contours,
        &region,
        f.pixel_mm,
        &sort.grasp,
    )
    .map_err(Error::input)?;
    result.grasps = candidates
        .iter()
        .take(sort.max_grasps)
        .map(|c| {
            let [x, y] = c.ridge;
            let normal = surface_normal_camera(depth, cam, x, y, sort.normal_radius_px);
            Grasp {
                pixel: c.ridge,
                contours: c.contours,
                width_mm: c.width_mm,
                height_mm: c.height_mm,
                flatness: c.flatness,
                camera_mm: camera_point(depth, cam, x, y),
                approach: normal.map(|n| [-n[0], -n[1], -n[2]]),
            }
        })
        .collect();
    timer.lap("grasps");
    let (w, h) = (region.width(), region.height());
    result.ridges = Mask::from_fn(w, h, |x, y| region[(x, y)] && maps.ridges[(x, y)]);
    result.contours = Mask::from_fn(w, h, |x, y| region[(x, y)] && maps.contours[(x, y)]);
    Ok(())
}
