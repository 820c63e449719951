//! CPU reference of every clothsort stage: plain, readable, tested. Each module is one stage
//! and is the definition of what that stage computes; the GPU shaders in `shaders/` carry the
//! same names and are tested against these functions.
pub mod bsp;
pub mod bspline_surface;
pub mod components;
pub mod contours;
pub mod curvature;
pub mod distance_transform;
pub mod finddd;
pub mod grasp;
pub mod grid;
pub mod height_map;
pub mod lbp;
pub mod majority_filter;
pub mod plane;
pub mod pyramid;
pub mod ridges;
pub mod rng;
pub mod segmentation;
pub mod shape_index;
mod symmetric;
#[cfg(test)]
mod test_support;
pub mod thinning;
pub mod tsd;
