//! `--camera` and `--fov-deg`: the lens stated on the command line, shared by every command
//! that computes features.

use crate::camera::Lens;
use crate::error::Result;
use clap::Args;

/// The depth camera, when the frames do not state it. Precedence, per frame: a manifest row's
/// own fx,fy,cx,cy > --camera / --fov-deg > [camera] in --params (or the model's) > a 58
/// degree horizontal field of view (then a `note:` says so).
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct LensArgs {
    /// Pinhole intrinsics of the depth camera in pixels, FX,FY,CX,CY (wins over [camera] in
    /// --params; a manifest row's own fx,fy,cx,cy win over it).
    #[arg(
        long,
        value_name = "FX,FY,CX,CY",
        allow_hyphen_values = true,
        conflicts_with = "fov_deg"
    )]
    pub camera: Option<String>,
    /// Horizontal field of view of the depth camera in degrees: fx = fy for each frame's width,
    /// principal point centred (same precedence as --camera).
    #[arg(long, value_name = "DEG")]
    pub fov_deg: Option<f64>,
}

impl LensArgs {
    /// The lens the flags state, checked (one-line errors naming the flag, exit status 2).
    ///
    /// ```
    /// use clothsort::camera::Lens;
    /// use clothsort::cli::LensArgs;
    /// let a = LensArgs { camera: None, fov_deg: Some(45.0) };
    /// assert_eq!(a.lens().unwrap(), Some(Lens::FovDeg(45.0)));
    /// assert_eq!(LensArgs::default().lens().unwrap(), None);
    /// assert!(LensArgs { camera: Some("1,2".into()), fov_deg: None }.lens().is_err());
    /// ```
    pub fn lens(&self) -> Result<Option<Lens>> {
        match (&self.camera, self.fov_deg) {
            (Some(text), _) => Lens::parse_intrinsics("--camera", text).map(Some),
            (None, Some(deg)) => Lens::fov("--fov-deg", deg).map(Some),
            (None, None) => Ok(None),
        }
    }
}
