//! Conditions: what varies between real set-ups (sensor, lens, distance, resolution, noise,
//! quantisation, randomised garments), one per rendering of every configuration.
//!
//! A dataset is rendered under one or more conditions. Every condition sees the same cloth
//! (item, folds, wrinkles, pose: the same seeded streams), only the camera and the sensor
//! differ, so item-level folds keep an item's frames of every condition together. A
//! conditions file (`synth --conditions FILE.toml`) lists them:
//!
//! ```toml
//! [[condition]]
//! name = "stereo-n1-f58"  # the manifest's `sensor` column and the folder name
//! sensor = "stereo"        # stereo | xtion
//! noise_scale = 1.0        # the rest optional, defaults as shown
//! depth_unit_mm = 0.1
//! fov_deg = 58.0
//! distance_mm = [700.0, 900.0]  # default: 700-900 mm scaled by the lens (see `Condition`)
//! width = 640
//! height = 480
//! randomise = false
//! ```

use super::sensor::{deepest_reading_mm, Readout, Sensor, DEFAULT_DISTANCE_MM, DEPTH_UNIT_MM};
use super::MAX_SIDE;
use crate::error::{Error, Result};
use kernels_ref::plane::Intrinsics;
use serde::Deserialize;
use std::path::Path;

/// The horizontal field of view (degrees) of the default lens (`Intrinsics::default_for`).
pub const DEFAULT_FOV_DEG: f64 = 58.0;
/// Fields of view (degrees) the generator accepts.
pub const FOV_RANGE_DEG: [f64; 2] = [20.0, 90.0];
/// Camera-to-table distances (mm) the generator accepts.
pub const DISTANCE_RANGE_MM: [f64; 2] = [200.0, 4000.0];
/// The largest noise scale accepted (a hundred times the model's noise is no sensor).
pub const MAX_NOISE_SCALE: f64 = 100.0;

/// One way of seeing every configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Condition {
    /// Folder name and the manifest's `sensor` column.
    pub name: String,
    pub sensor: Sensor,
    /// Multiplies the sensor model's depth noise.
    pub noise_scale: f64,
    /// Millimetres per unit of the stored 16-bit depth.
    pub depth_unit_mm: f64,
    /// Horizontal field of view (degrees); fx = fy from it, principal point centred.
    pub fov_deg: f64,
    /// Camera-to-table range (mm); `None`: 700-900 mm times [`Condition::lens_scale`].
    pub distance_mm: Option<[f64; 2]>,
    pub width: usize,
    pub height: usize,
    /// Domain-randomised garments and table (see `synth::randomise`).
    pub randomise: bool,
}

impl Condition {
    /// The camera: fx = fy = width / (2 tan(fov / 2)), principal point at the centre (the
    /// default lens's intrinsics exactly at 58 degrees).
    pub fn camera(&self) -> Intrinsics {
        let f = self.width as f64 / (2.0 * (self.fov_deg / 2.0).to_radians().tan());
        Intrinsics {
            fx: f,
            fy: f,
            cx: (self.width as f64 - 1.0) / 2.0,
            cy: (self.height as f64 - 1.0) / 2.0,
        }
    }

    /// tan(29 deg) / tan(fov / 2): how much farther a lens narrower than the default one
    /// stands to see the same table area (1 at 58 degrees).
    pub fn lens_scale(&self) -> f64 {
        (DEFAULT_FOV_DEG / 2.0).to_radians().tan() / (self.fov_deg / 2.0).to_radians().tan()
    }

    /// The camera-to-table range (mm) this condition draws from.
    pub fn distance_range_mm(&self) -> [f64; 2] {
        self.distance_mm.unwrap_or_else(|| {
            let k = self.lens_scale();
            [DEFAULT_DISTANCE_MM[0] * k, DEFAULT_DISTANCE_MM[1] * k]
        })
    }

    /// The distance for a configuration whose reference draw (in the default 700-900 mm)
    /// is `reference_mm`: the same relative place in this condition's range.
    pub(crate) fn distance_for(&self, reference_mm: f64) -> f64 {
        match self.distance_mm {
            None => reference_mm * self.lens_scale(),
            Some([lo, hi]) => {
                let [r0, r1] = DEFAULT_DISTANCE_MM;
                lo + (hi - lo) * (reference_mm - r0) / (r1 - r0)
            }
        }
    }

    pub fn readout(&self) -> Readout {
        Readout { noise_scale: self.noise_scale, depth_unit_mm: self.depth_unit_mm }
    }

    /// Validates the values; `setting(key)` names a setting in the error (a flag, or a key
    /// of a conditions file).
    pub(crate) fn check(&self, setting: &dyn Fn(&str) -> String) -> Result<()> {
        let bad =
            |key: &str, what: String| Err(Error::parameter(format!("{} {what}", setting(key))));
        for (key, v) in [("width", self.width), ("height", self.height)] {
            if !(64..=MAX_SIDE).contains(&v) {
                return bad(key, format!("{v} must be in 64..={MAX_SIDE}"));
            }
        }
        if !(self.noise_scale.is_finite() && (0.0..=MAX_NOISE_SCALE).contains(&self.noise_scale)) {
            return bad(
                "noise_scale",
                format!("{} must be in 0..={MAX_NOISE_SCALE}", self.noise_scale),
            );
        }
        let [f0, f1] = FOV_RANGE_DEG;
        if !(self.fov_deg.is_finite() && (f0..=f1).contains(&self.fov_deg)) {
            return bad("fov_deg", format!("{} must be in {f0}..={f1} degrees", self.fov_deg));
        }
        if let Some([lo, hi]) = self.distance_mm {
            let [d0, d1] = DISTANCE_RANGE_MM;
            let inside = |v: f64| v.is_finite() && (d0..=d1).contains(&v);
            if !(inside(lo) && inside(hi) && lo <= hi) {
                return bad(
                    "distance_mm",
                    format!("{lo},{hi} must be MIN,MAX with {d0} <= MIN <= MAX <= {d1} mm"),
                );
            }
        }
        let unit = self.depth_unit_mm;
        if !(unit.is_finite() && unit > 0.0 && unit <= 10.0) {
            return bad("depth_unit_mm", format!("{unit} must be in (0, 10] mm"));
        }
        let deepest = deepest_reading_mm(self.distance_range_mm()[1]);
        if deepest / unit > 65535.0 {
            return bad(
                "depth_unit_mm",
                format!(
                    "{unit} overflows 16 bits: the table lies up to {deepest:.0} mm away, so the \
                     unit must be at least {:.4} mm",
                    deepest / 65535.0
                ),
            );
        }
        Ok(())
    }

    /// The key of what a rendering depends on: conditions with equal keys share the true
    /// depth and mask and differ only in the sensor's readout.
    pub(crate) fn render_key(&self) -> (usize, usize, u64, Option<[u64; 2]>, bool) {
        let distance = self.distance_mm.map(|[a, b]| [a.to_bits(), b.to_bits()]);
        (self.width, self.height, self.fov_deg.to_bits(), distance, self.randomise)
    }
}

impl Default for Condition {
    /// The stereo sensor at today's defaults: 640x480, the 58 degree lens, 700-900 mm.
    fn default() -> Self {
        Condition {
            name: Sensor::Stereo.name().to_string(),
            sensor: Sensor::Stereo,
            noise_scale: 1.0,
            depth_unit_mm: DEPTH_UNIT_MM,
            fov_deg: DEFAULT_FOV_DEG,
            distance_mm: None,
            width: 640,
            height: 480,
            randomise: false,
        }
    }
}

/// A condition as a conditions file states it.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    name: String,
    sensor: Sensor,
    noise_scale: Option<f64>,
    depth_unit_mm: Option<f64>,
    fov_deg: Option<f64>,
    distance_mm: Option<[f64; 2]>,
    width: Option<usize>,
    height: Option<usize>,
    randomise: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConditionsFile {
    condition: Vec<Entry>,
}

/// Whether `name` can be a folder name on every platform and a CSV field as is.
pub(crate) fn filename_safe(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c))
}

/// Reads and checks a conditions file (TOML, `[[condition]]` tables; see the module docs).
/// Every error is one line naming the file.
pub fn read_conditions(path: &Path) -> Result<Vec<Condition>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let file = path.display();
    let parsed: ConditionsFile =
        toml::from_str(&text).map_err(|e| Error::parameter(format!("{file}: {e}")))?;
    if parsed.condition.is_empty() {
        return Err(Error::parameter(format!("{file}: no [[condition]] given")));
    }
    let d = Condition::default();
    let mut out: Vec<Condition> = Vec::new();
    for e in parsed.condition {
        if !filename_safe(&e.name) {
            return Err(Error::parameter(format!(
                "{file}: condition name `{}` must be 1-64 of A-Z a-z 0-9 . _ - (not starting \
                 with .)",
                e.name
            )));
        }
        if out.iter().any(|c| c.name == e.name) {
            return Err(Error::parameter(format!(
                "{file}: condition name `{}` given twice",
                e.name
            )));
        }
        let c = Condition {
            sensor: e.sensor,
            noise_scale: e.noise_scale.unwrap_or(d.noise_scale),
            depth_unit_mm: e.depth_unit_mm.unwrap_or(d.depth_unit_mm),
            fov_deg: e.fov_deg.unwrap_or(d.fov_deg),
            distance_mm: e.distance_mm,
            width: e.width.unwrap_or(d.width),
            height: e.height.unwrap_or(d.height),
            randomise: e.randomise.unwrap_or(d.randomise),
            name: e.name,
        };
        c.check(&|key| format!("{file}: condition `{}`: {key}", c.name))?;
        out.push(c);
    }
    Ok(out)
}
