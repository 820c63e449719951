//! The sorting perception of the paper's application (IV): a pile of garments on a table, seen
//! by the depth camera, becomes segments, a target (the largest garment on top), its category,
//! and ranked grasp points on its folds; [`sim`] measures all of it on generated piles.
//!
//! One frame, in order ([`sort_scene`]):
//! 1. the table plane (RANSAC, as the recognition pipeline fits it) and every pixel's height
//!    above it; the pile is what stands higher than `height.garment_threshold_mm`;
//! 2. Felzenszwalb-Huttenlocher segmentation of the pile on heights and normals
//!    ([`kernels_ref::segmentation`]);
//! 3. the occlusion order along segment borders, and the target: the largest segment no other
//!    segment covers;
//! 4. the recognition pipeline on the target alone (its mask as the garment, the rest of the
//!    pile left out), then the model;
//! 5. grasp triplets (ridge point, two contour points) on the target ([`kernels_ref::grasp`]),
//!    ranked by flatness, with camera coordinates and approach directions.

mod file;
pub mod scene;
pub mod sim;
pub mod viz;

pub use file::{scene_json, sort_scene_depth};
pub use scene::{sort_scene, Grasp, SceneInput, SceneResult, SegmentInfo, SortParams};
