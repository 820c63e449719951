//! Which pinhole camera a frame is computed with, and where that choice came from.
//!
//! The intrinsics set the pixel footprint on the garment (`pixel_mm` = median depth / fx), so
//! the blocks that measure in millimetres (shape index, TSD, BSP) change with them. Precedence,
//! per frame: a manifest row's own `fx,fy,cx,cy` > `--camera` / `--fov-deg` > `[camera]` of
//! the stage parameters (`--params`, or a model's) > a 58 degree horizontal field of view
//! centred on the image ([`Intrinsics::default_for`]). A run that defaulted any frame says so
//! once, with [`CameraTally::note`].

use crate::error::{Error, Result};
use kernels_ref::plane::Intrinsics;
use serde::Serialize;

/// Where a frame's intrinsics came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraSource {
    /// The manifest row's `fx,fy,cx,cy`.
    Manifest,
    /// `--camera` or `--fov-deg` (or `sort-scene`'s `--fx ...`).
    Flag,
    /// `[camera]` of the stage parameters (`--params`, or the model's).
    Params,
    /// Nothing stated: an assumed lens.
    Default,
}

impl CameraSource {
    /// The name written in the JSON outputs (`camera_source`).
    pub fn name(self) -> &'static str {
        match self {
            CameraSource::Manifest => "manifest",
            CameraSource::Flag => "flag",
            CameraSource::Params => "params",
            CameraSource::Default => "default",
        }
    }
}

/// The intrinsics a frame was computed with, and their source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UsedCamera {
    pub intrinsics: Intrinsics,
    pub source: CameraSource,
}

/// The lens a command-line flag states: fixed intrinsics, or a horizontal field of view that
/// gives each frame size its own focal length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lens {
    /// `--camera FX,FY,CX,CY`.
    Intrinsics(Intrinsics),
    /// `--fov-deg DEG`: fx = fy from the horizontal field of view, principal point centred.
    FovDeg(f64),
}

impl Lens {
    /// The intrinsics for a `w x h` frame.
    ///
    /// ```
    /// use clothsort::camera::Lens;
    /// // A 90 degree lens on a 640 px wide frame: fx = 320 / tan(45 deg) = 320.
    /// let c = Lens::FovDeg(90.0).intrinsics(640, 480);
    /// assert!((c.fx - 320.0).abs() < 1e-9 && c.fx == c.fy);
    /// assert_eq!((c.cx, c.cy), (319.5, 239.5));
    /// ```
    pub fn intrinsics(&self, w: usize, h: usize) -> Intrinsics {
        match *self {
            Lens::Intrinsics(c) => c,
            Lens::FovDeg(deg) => {
                let f = w as f64 / (2.0 * (deg / 2.0).to_radians().tan());
                Intrinsics { fx: f, fy: f, cx: (w as f64 - 1.0) / 2.0, cy: (h as f64 - 1.0) / 2.0 }
            }
        }
    }

    /// Parses `FX,FY,CX,CY` (pixels); errors name `flag`.
    ///
    /// ```
    /// use clothsort::camera::Lens;
    /// assert!(Lens::parse_intrinsics("--camera", "570.3,570.3,319.5,239.5").is_ok());
    /// assert!(Lens::parse_intrinsics("--camera", "570,570,320").is_err());
    /// assert!(Lens::parse_intrinsics("--camera", "0,570,320,240").is_err());
    /// ```
    pub fn parse_intrinsics(flag: &str, text: &str) -> Result<Lens> {
        let bad = |why: &str| Error::parameter(format!("{flag} `{text}`: {why}"));
        let values: Vec<f64> = text
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad("expected four numbers FX,FY,CX,CY (pixels)"))?;
        let [fx, fy, cx, cy] = values[..] else {
            return Err(bad("expected four numbers FX,FY,CX,CY (pixels)"));
        };
        let c = Intrinsics { fx, fy, cx, cy };
        if !intrinsics_valid(&c) {
            return Err(bad("fx and fy must be finite and > 0, cx and cy finite"));
        }
        Ok(Lens::Intrinsics(c))
    }

    /// A field of view in degrees, `0 < deg < 180`; errors name `flag`.
    pub fn fov(flag: &str, deg: f64) -> Result<Lens> {
        if !(deg.is_finite() && deg > 0.0 && deg < 180.0) {
            return Err(Error::parameter(format!(
                "{flag} {deg}: a horizontal field of view must be > 0 and < 180 degrees"
            )));
        }
        Ok(Lens::FovDeg(deg))
    }
}

/// Whether `c` is a usable pinhole camera: positive finite focal lengths, a finite centre.
pub fn intrinsics_valid(c: &Intrinsics) -> bool {
    [c.fx, c.fy].iter().all(|f| f.is_finite() && *f > 0.0) && c.cx.is_finite() && c.cy.is_finite()
}

/// The camera of a `w x h` frame by the precedence of the module documentation.
///
/// ```
/// use clothsort::camera::{resolve, CameraSource, Lens};
/// use kernels_ref::plane::Intrinsics;
/// let row = Intrinsics { fx: 500.0, fy: 500.0, cx: 320.0, cy: 240.0 };
/// let lens = Lens::FovDeg(45.0);
/// assert_eq!(resolve(Some(row), Some(&lens), None, 640, 480).source, CameraSource::Manifest);
/// assert_eq!(resolve(None, Some(&lens), Some(row), 640, 480).source, CameraSource::Flag);
/// assert_eq!(resolve(None, None, Some(row), 640, 480).source, CameraSource::Params);
/// let d = resolve(None, None, None, 640, 480);
/// assert_eq!((d.source, d.intrinsics), (CameraSource::Default, Intrinsics::default_for(640, 480)));
/// ```
pub fn resolve(
    manifest: Option<Intrinsics>,
    flag: Option<&Lens>,
    params: Option<Intrinsics>,
    w: usize,
    h: usize,
) -> UsedCamera {
    let (intrinsics, source) = match (manifest, flag, params) {
        (Some(c), _, _) => (c, CameraSource::Manifest),
        (None, Some(lens), _) => (lens.intrinsics(w, h), CameraSource::Flag),
        (None, None, Some(c)) => (c, CameraSource::Params),
        (None, None, None) => (Intrinsics::default_for(w, h), CameraSource::Default),
    };
    UsedCamera { intrinsics, source }
}

/// Which sensor's default intrinsics a pile frame takes when nothing states its camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraSensor {
    /// The generator's camera (58 degree horizontal field of view), scaled to the frame.
    Stereo,
    /// The ASUS Xtion's factory VGA intrinsics (fx = fy = 570.3), scaled to the frame.
    Xtion,
}

/// The camera of a pile frame for the sorting perception (its features and its grasps'
/// camera coordinates): a stated lens, or any of `fx, fy, cx, cy` (the rest from the
/// model's `[camera]` or the sensor's defaults), over the model's `[camera]`, over the
/// sensor's defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneCamera {
    pub sensor: CameraSensor,
    pub lens: Option<Lens>,
    pub fx: Option<f64>,
    pub fy: Option<f64>,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
}

impl SceneCamera {
    /// The sensor's defaults, nothing stated.
    pub fn of_sensor(sensor: CameraSensor) -> SceneCamera {
        SceneCamera { sensor, lens: None, fx: None, fy: None, cx: None, cy: None }
    }

    /// The camera of a `w x h` frame, with `base` the model's `[camera]`: see the type.
    /// Errors ([`Error::Parameter`]) when `fx..cy` come with a lens, or give invalid
    /// intrinsics.
    ///
    /// ```
    /// use clothsort::camera::{CameraSensor, CameraSource, SceneCamera};
    /// let mut c = SceneCamera::of_sensor(CameraSensor::Xtion);
    /// let used = c.resolve(320, 240, None)?;
    /// assert_eq!((used.source, used.intrinsics.fx), (CameraSource::Default, 570.3 / 2.0));
    /// c.fx = Some(300.0);
    /// let used = c.resolve(320, 240, None)?;
    /// assert_eq!((used.source, used.intrinsics.fx, used.intrinsics.cx), (CameraSource::Flag, 300.0, 159.5));
    /// # Ok::<(), clothsort::error::Error>(())
    /// ```
    pub fn resolve(&self, w: usize, h: usize, base: Option<Intrinsics>) -> Result<UsedCamera> {
        let stated = [self.fx, self.fy, self.cx, self.cy].iter().any(Option::is_some);
        if let Some(lens) = self.lens {
            if stated {
                return Err(Error::parameter(
                    "fx, fy, cx, cy cannot go with a lens stated as intrinsics or a field of view",
                ));
            }
            return Ok(UsedCamera {
                intrinsics: lens.intrinsics(w, h),
                source: CameraSource::Flag,
            });
        }
        let source = match (stated, base) {
            (true, _) => CameraSource::Flag,
            (false, Some(_)) => CameraSource::Params,
            (false, None) => CameraSource::Default,
        };
        Ok(UsedCamera { intrinsics: self.intrinsics(w, h, base)?, source })
    }

    /// The intrinsics for a `w x h` frame from `fx..cy`: those given, the rest from `base`
    /// (the model's camera) or the sensor's defaults.
    fn intrinsics(&self, w: usize, h: usize, base: Option<Intrinsics>) -> Result<Intrinsics> {
        let default = base.unwrap_or_else(|| match self.sensor {
            CameraSensor::Stereo => Intrinsics::default_for(w, h),
            CameraSensor::Xtion => {
                let f = 570.3 * w as f64 / 640.0;
                Intrinsics { fx: f, fy: f, cx: (w as f64 - 1.0) / 2.0, cy: (h as f64 - 1.0) / 2.0 }
            }
        });
        let cam = Intrinsics {
            fx: self.fx.unwrap_or(default.fx),
            fy: self.fy.unwrap_or(default.fy),
            cx: self.cx.unwrap_or(default.cx),
            cy: self.cy.unwrap_or(default.cy),
        };
        if !intrinsics_valid(&cam) {
            return Err(Error::parameter(format!(
                "camera intrinsics fx {} fy {} cx {} cy {}: focal lengths must be finite and \
                 > 0, the principal point finite",
                cam.fx, cam.fy, cam.cx, cam.cy
            )));
        }
        Ok(cam)
    }
}

/// The horizontal field of view (degrees) of `c` on a frame `w` pixels wide.
pub fn horizontal_fov_deg(c: &Intrinsics, w: usize) -> f64 {
    2.0 * (w as f64 / (2.0 * c.fx)).atan().to_degrees()
}

/// The `camera` and `camera_source` fields of a frame's JSON.
pub fn camera_json(c: &UsedCamera) -> (serde_json::Value, serde_json::Value) {
    let i = &c.intrinsics;
    (serde_json::json!({ "fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy }), c.source.name().into())
}

/// How many frames of a run had their camera assumed, and one of them to name the lens by.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraTally {
    pub frames: usize,
    pub defaulted: usize,
    /// The first defaulted frame's intrinsics and size.
    pub example: Option<(Intrinsics, usize, usize)>,
}

impl CameraTally {
    /// Counts one frame of size `w x h`.
    pub fn add(&mut self, c: &UsedCamera, w: usize, h: usize) {
        self.frames += 1;
        if c.source == CameraSource::Default {
            self.defaulted += 1;
            self.example.get_or_insert((c.intrinsics, w, h));
        }
    }

    /// The run's `note:` line when any frame's camera was assumed.
    ///
    /// ```
    /// use clothsort::camera::{resolve, CameraTally};
    /// let mut t = CameraTally::default();
    /// t.add(&resolve(None, None, None, 640, 480), 640, 480);
    /// assert_eq!(
    ///     t.note().unwrap(),
    ///     "note: no camera stated for 1 of 1 frames; assumed a 58 degree horizontal field of \
    ///      view (fx = fy = 577.3 px at 640x480); state it with --camera, --fov-deg, manifest \
    ///      columns fx,fy,cx,cy or [camera] in --params"
    /// );
    /// ```
    pub fn note(&self) -> Option<String> {
        let (c, w, h) = self.example?;
        let fov = format!("{:.1}", horizontal_fov_deg(&c, w));
        let fov = fov.strip_suffix(".0").unwrap_or(&fov);
        let focal = if (c.fx - c.fy).abs() < 1e-9 {
            format!("fx = fy = {:.1} px", c.fx)
        } else {
            format!("fx = {:.1} px, fy = {:.1} px", c.fx, c.fy)
        };
        Some(format!(
            "note: no camera stated for {} of {} frames; assumed a {fov} degree horizontal field \
             of view ({focal} at {w}x{h}); state it with --camera, --fov-deg, manifest columns \
             fx,fy,cx,cy or [camera] in --params",
            self.defaulted, self.frames
        ))
    }

    /// Prints [`Self::note`] on stderr, if there is one.
    pub fn print_note(&self) {
        if let Some(n) = self.note() {
            eprintln!("{n}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_cameras_resolve_like_the_other_commands() {
        let model = Intrinsics { fx: 400.0, fy: 400.0, cx: 300.0, cy: 200.0 };
        let of = SceneCamera::of_sensor;
        // Nothing stated: the sensor's defaults, reported as assumed.
        let d = of(CameraSensor::Xtion).resolve(320, 240, None).unwrap();
        assert_eq!(d.source, CameraSource::Default);
        assert_eq!((d.intrinsics.fx, d.intrinsics.cx), (570.3 / 2.0, 159.5));
        let d = of(CameraSensor::Stereo).resolve(320, 240, None).unwrap();
        assert_eq!(d.intrinsics, Intrinsics::default_for(320, 240));
        // The model's [camera], then any of fx .. cy over it, then a stated lens.
        let params = of(CameraSensor::Stereo).resolve(320, 240, Some(model)).unwrap();
        assert_eq!(params.source, CameraSource::Params);
        let fx = SceneCamera { fx: Some(500.0), ..of(CameraSensor::Stereo) };
        let c = fx.resolve(320, 240, Some(model)).unwrap();
        assert_eq!(
            (c.source, c.intrinsics.fx, c.intrinsics.cx),
            (CameraSource::Flag, 500.0, 300.0)
        );
        let fov = Some(Lens::FovDeg(90.0));
        let c = SceneCamera { lens: fov, ..of(CameraSensor::Xtion) };
        let c = c.resolve(320, 240, Some(model)).unwrap();
        assert_eq!(c.source, CameraSource::Flag);
        assert!((c.intrinsics.fx - 160.0).abs() < 1e-9, "{}", c.intrinsics.fx);
        // Both kinds at once (serve's query can ask for it) are refused, as are bad values.
        assert!(SceneCamera { lens: fov, ..fx }.resolve(320, 240, None).is_err());
        let bad = SceneCamera { fy: Some(-1.0), ..of(CameraSensor::Stereo) };
        assert!(matches!(bad.resolve(320, 240, None), Err(Error::Parameter { .. })));
    }

    #[test]
    fn fov_gives_each_frame_size_its_focal_length() {
        // tan(29 deg) = 0.5543091, so the 58 degree lens has fx = 320 / 0.5543091 = 577.2953.
        let lens = Lens::FovDeg(58.0);
        let vga = lens.intrinsics(640, 480);
        assert!((vga.fx - 577.2953).abs() < 1e-4, "{}", vga.fx);
        assert_eq!(vga, Intrinsics::default_for(640, 480));
        let qvga = lens.intrinsics(320, 240);
        assert!((qvga.fx - vga.fx / 2.0).abs() < 1e-9);
        assert!((horizontal_fov_deg(&qvga, 320) - 58.0).abs() < 1e-9);
    }

    #[test]
    fn bad_lenses_are_refused_naming_the_flag() {
        let e = Lens::parse_intrinsics("--camera", "570,x,320,240").unwrap_err();
        assert!(e.to_string().contains("--camera `570,x,320,240`"), "{e}");
        assert_eq!(e.exit_code(), 2);
        assert!(Lens::parse_intrinsics("--camera", "570,570,inf,240").is_err());
        assert!(Lens::parse_intrinsics("--camera", "570,570,320,240,1").is_err());
        for deg in [0.0, -5.0, 180.0, f64::NAN] {
            let e = Lens::fov("--fov-deg", deg).unwrap_err();
            assert!(e.to_string().contains("--fov-deg"), "{e}");
        }
        assert_eq!(Lens::fov("--fov-deg", 15.0).unwrap(), Lens::FovDeg(15.0));
    }

    #[test]
    fn tally_counts_only_defaulted_frames() {
        let mut t = CameraTally::default();
        let row = Intrinsics { fx: 500.0, fy: 510.0, cx: 10.0, cy: 10.0 };
        t.add(&resolve(Some(row), None, None, 32, 24), 32, 24);
        assert_eq!(t.note(), None);
        t.add(&resolve(None, None, None, 320, 240), 320, 240);
        t.add(&resolve(None, None, None, 640, 480), 640, 480);
        assert_eq!((t.frames, t.defaulted), (3, 2));
        let note = t.note().unwrap();
        assert!(note.starts_with("note: no camera stated for 2 of 3 frames"), "{note}");
        assert!(note.contains("fx = fy = 288.6 px at 320x240"), "{note}");
    }
}
