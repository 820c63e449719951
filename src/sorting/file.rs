//! The sorting perception on files: what `sort-scene` and `serve`'s `/v1/sort-scene` both
//! run, and the JSON they both answer.

use super::scene::{sort_scene, SceneInput, SceneResult, SortParams};
use crate::camera::SceneCamera;
use crate::error::Result;
use crate::io::{read_depth_from, read_mask_from, DepthReadOptions, Source};
use crate::recogniser::Recogniser;
use kernels_ref::grid::Grid;
use std::path::Path;

/// The sorting perception on one depth map (and an optional table mask), from files or from
/// their bytes: what `sort-scene` and `serve` run. Errors name the depth source. Returns the depth (mm) read, for a picture, and the result.
pub fn sort_scene_depth(
    recogniser: &Recogniser,
    sort: &SortParams,
    camera: &SceneCamera,
    depth_source: &Source<'_>,
    mask_table: Option<&Source<'_>>,
    read: &DepthReadOptions,
) -> Result<(Grid<f32>, SceneResult)> {
    let shown_as = depth_source.name();
    let depth = read_depth_from(depth_source, read)?;
    let (w, h) = (depth.width(), depth.height());
    let area = match mask_table {
        Some(m) => Some(read_mask_from(m, w, h, read.max_pixels)?.map(|&v| v != 0)),
        None => None,
    };
    let mut feature_params = recogniser.model().feature_params.clone();
    feature_params.camera = Some(camera.resolve(w, h, feature_params.camera)?.intrinsics);
    let params = feature_params.check()?.with_finddd(recogniser.model().uses_finddd());
    let input = SceneInput { depth: &depth, table_area: area.as_ref() };
    let result = sort_scene(recogniser, &params, sort, &input).map_err(|e| e.in_file(shown_as))?;
    Ok((depth, result))
}

/// The JSON of one result: the scene, with the timings and scores as objects and the frame
/// named `depth`.
pub fn scene_json(depth: &Path, r: &SceneResult) -> serde_json::Value {
    let mut v = serde_json::to_value(r).expect("a scene result serialises");
    let timings: serde_json::Map<String, serde_json::Value> =
        r.timings_ms.iter().map(|(k, t)| (k.clone(), (*t).into())).collect();
    let scores: serde_json::Map<String, serde_json::Value> =
        r.scores.iter().map(|(k, s)| (k.clone(), (*s).into())).collect();
    v["timings_ms"] = timings.into();
    v["scores"] = scores.into();
    v["depth"] = depth.display().to_string().into();
    v
}
