//! Every stage parameter of the per-frame pipeline in one tree, read from TOML or JSON and
//! validated once into [`CheckedParams`] (the linfa pattern: nothing downstream re-checks).

use crate::camera::{intrinsics_valid, resolve, Lens, UsedCamera};
use crate::error::{Error, Result};
use kernels_ref::bsp::BspParams;
use kernels_ref::bspline_surface::SurfaceParams;
use kernels_ref::contours::ContourParams;
use kernels_ref::finddd::FindddParams;
use kernels_ref::height_map::HeightMapParams;
use kernels_ref::lbp::LbpParams;
use kernels_ref::plane::Intrinsics;
use kernels_ref::ridges::RidgeParams;
use kernels_ref::shape_index::ShapeIndexParams;
use kernels_ref::tsd::TsdParams;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// All per-frame parameters. Missing fields take their defaults, unknown fields are errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureParams {
    /// Pinhole intrinsics of the depth camera; absent = a 58 degree horizontal field of view
    /// centred on the image (Xtion class).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<Intrinsics>,
    /// Footprint of one pixel on the garment (mm); absent = median garment depth / fx.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixel_mm: Option<f64>,
    pub height: HeightMapParams,
    pub surface: SurfaceParams,
    pub shape_index: ShapeIndexParams,
    pub lbp: LbpParams,
    pub ridges: RidgeParams,
    pub contours: ContourParams,
    pub tsd: TsdParams,
    pub bsp: BspParams,
    /// The FINDDD baseline's regions (Ramisa et al. 2013), computed beside the paper's
    /// features so that one extraction serves both.
    pub finddd: FindddParams,
}

/// Parameters that passed [`FeatureParams::check`], whether the FINDDD stage runs, and the
/// cameras stated beside them (a flag's lens, a manifest row's intrinsics): what
/// [`CheckedParams::camera_for`] resolves.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedParams {
    params: FeatureParams,
    finddd: bool,
    lens: Option<Lens>,
    frame_camera: Option<Intrinsics>,
}

impl std::ops::Deref for CheckedParams {
    type Target = FeatureParams;
    fn deref(&self) -> &FeatureParams {
        &self.params
    }
}

impl CheckedParams {
    /// The same parameters with the FINDDD stage on or off. A model without the F block
    /// turns it off: its descriptors would be computed for nothing (10-20 ms at 640x480).
    ///
    /// ```
    /// let p = clothsort::params::CheckedParams::default();
    /// assert!(p.computes_finddd());
    /// assert!(!p.with_finddd(false).computes_finddd());
    /// ```
    pub fn with_finddd(self, on: bool) -> CheckedParams {
        CheckedParams { finddd: on, ..self }
    }

    /// Whether the pipeline computes FINDDD descriptors (otherwise it leaves them empty).
    pub fn computes_finddd(&self) -> bool {
        self.finddd
    }

    /// The same parameters with a lens stated on the command line (`--camera`, `--fov-deg`),
    /// which wins over `[camera]`.
    pub fn with_lens(self, lens: Option<Lens>) -> CheckedParams {
        CheckedParams { lens, ..self }
    }

    /// The parameters for one manifest frame: its own intrinsics, when the row states them,
    /// win over every other camera.
    pub fn for_frame(&self, camera: Option<Intrinsics>) -> CheckedParams {
        CheckedParams { frame_camera: camera, ..self.clone() }
    }

    /// The camera of a `w x h` frame: the manifest row's, the flag's, `[camera]`, or the
    /// 58 degree default, in that order (see [`crate::camera`]).
    ///
    /// ```
    /// use clothsort::camera::{CameraSource, Lens};
    /// let p = clothsort::params::CheckedParams::default();
    /// assert_eq!(p.camera_for(640, 480).source, CameraSource::Default);
    /// let p = p.with_lens(Some(Lens::FovDeg(40.0)));
    /// assert_eq!(p.camera_for(640, 480).source, CameraSource::Flag);
    /// ```
    pub fn camera_for(&self, w: usize, h: usize) -> UsedCamera {
        resolve(self.frame_camera, self.lens.as_ref(), self.params.camera, w, h)
    }
}

impl Default for CheckedParams {
    fn default() -> Self {
        FeatureParams::default().check().expect("the default parameters are valid")
    }
}

impl FeatureParams {
    /// Validates every stage's parameters once.
    ///
    /// ```
    /// let mut p = clothsort::params::FeatureParams::default();
    /// p.surface.control_spacing_px = 0.5;
    /// assert!(p.check().is_err());
    /// ```
    pub fn check(self) -> Result<CheckedParams> {
        let checks = [
            self.height.validate(),
            self.surface.validate(),
            self.shape_index.validate(),
            self.lbp.validate(),
            self.ridges.validate(),
            self.contours.validate(),
            self.tsd.validate(),
            self.bsp.validate(),
            self.finddd.validate(),
        ];
        checks
            .into_iter()
            .collect::<std::result::Result<(), String>>()
            .map_err(Error::parameter)?;
        if let Some(c) = &self.camera {
            if !intrinsics_valid(c) {
                return Err(Error::parameter("camera: fx and fy must be > 0, cx and cy finite"));
            }
        }
        if let Some(mm) = self.pixel_mm {
            if !(mm.is_finite() && mm > 0.0) {
                return Err(Error::parameter(format!("pixel_mm must be > 0, got {mm}")));
            }
        }
        Ok(CheckedParams { params: self, finddd: true, lens: None, frame_camera: None })
    }

    /// Reads a parameter file: JSON when it ends in `.json`, TOML otherwise.
    pub fn from_file(path: &Path) -> Result<FeatureParams> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let is_json = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
        let parsed = if is_json {
            serde_json::from_str(&text).map_err(|e| e.to_string())
        } else {
            toml::from_str(&text).map_err(|e| e.to_string())
        };
        parsed.map_err(|e| Error::parameter(format!("{}: {e}", path.display())))
    }

    /// The parameters as TOML (`json = false`) or pretty JSON.
    pub fn to_text(&self, json: bool) -> String {
        if json {
            serde_json::to_string_pretty(self).expect("parameters serialise")
        } else {
            toml::to_string(self).expect("parameters serialise")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_round_trip_through_toml_and_json() {
        let p = FeatureParams::default();
        let t: FeatureParams = toml::from_str(&p.to_text(false)).unwrap();
        let j: FeatureParams = serde_json::from_str(&p.to_text(true)).unwrap();
        assert_eq!(t, p);
        assert_eq!(j, p);
    }

    #[test]
    fn partial_files_override_only_what_they_name() {
        let p: FeatureParams = toml::from_str("[surface]\ncontrol_spacing_px = 12.0\n").unwrap();
        assert_eq!(p.surface.control_spacing_px, 12.0);
        assert_eq!(p.lbp, LbpParams::default());
        assert!(toml::from_str::<FeatureParams>("[surface]\nspacing = 3\n").is_err());
    }

    #[test]
    fn lbp_tolerance_and_first_level_are_read_and_checked() {
        let p: FeatureParams =
            toml::from_str("[lbp]\ntolerance_mm = 0.25\nfirst_level = 1\n").unwrap();
        assert_eq!((p.lbp.levels, p.lbp.tolerance_mm, p.lbp.first_level), (4, 0.25, 1));
        assert!(p.check().is_ok());
        let p: FeatureParams = toml::from_str("[lbp]\nlevels = 2\n").unwrap();
        assert_eq!((p.lbp.tolerance_mm, p.lbp.first_level), (0.05, 0));
        for bad in ["tolerance_mm = -0.5", "tolerance_mm = 101.0", "first_level = 5"] {
            let p: FeatureParams = toml::from_str(&format!("[lbp]\n{bad}\n")).unwrap();
            let e = p.check().unwrap_err().to_string();
            assert!(e.contains("lbp."), "{bad}: {e}");
        }
        assert!(toml::from_str::<FeatureParams>("[lbp]\ntolerance = 0.25\n").is_err());
    }
}
