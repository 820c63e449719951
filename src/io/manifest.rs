//! Dataset manifests: one CSV row per frame, `depth,mask,item,category,sensor,depth_scale_mm`
//! and optionally the frame's camera `fx,fy,cx,cy` (pixels), paths relative to the manifest.
//! Any label set works; reading checks everything a later command would trip over, and says
//! where.

use crate::error::{Error, Result};
use crate::io::write_atomic;
use kernels_ref::plane::Intrinsics;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// The columns every manifest has, in the order [`Manifest::write`] puts them.
pub const MANIFEST_COLUMNS: [&str; 6] =
    ["depth", "mask", "item", "category", "sensor", "depth_scale_mm"];

/// The optional camera columns (pixels): all four or none in the header; in a row, all four
/// or all empty (that frame's camera is then not stated).
pub const CAMERA_COLUMNS: [&str; 4] = ["fx", "fy", "cx", "cy"];

/// One frame of a dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestFrame {
    /// Depth map, resolved against the manifest's folder.
    pub depth: PathBuf,
    pub mask: Option<PathBuf>,
    /// The garment the frame shows: folds split by item, never by frame.
    pub item: String,
    pub category: String,
    pub sensor: String,
    pub depth_scale_mm: f32,
    /// The frame's pinhole intrinsics, when the manifest states them.
    pub camera: Option<Intrinsics>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Manifest {
    pub frames: Vec<ManifestFrame>,
}

impl Manifest {
    /// Reads and checks a manifest: known columns only (all six present, any order), every
    /// depth and mask file present, no frame listed twice, a positive depth scale, and at
    /// least two items per category (folds split by item).
    pub fn read(path: &Path) -> Result<Manifest> {
        let bad = |line: usize, what: String| {
            Error::input(format!("manifest {} line {line}: {what}", path.display()))
        };
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_path(path)
            .map_err(|e| csv_error(path, e))?;
        let header: Vec<String> =
            reader.headers().map_err(|e| csv_error(path, e))?.iter().map(str::to_string).collect();
        let column = |name: &str| header.iter().position(|h| h == name);
        let known = |h: &str| MANIFEST_COLUMNS.contains(&h) || CAMERA_COLUMNS.contains(&h);
        if let Some(unknown) = header.iter().find(|h| !known(h.as_str())) {
            return Err(bad(
                1,
                format!(
                    "unknown column `{unknown}` (expected {}, optionally {})",
                    MANIFEST_COLUMNS.join(","),
                    CAMERA_COLUMNS.join(",")
                ),
            ));
        }
        let mut index = [0usize; 6];
        for (slot, name) in index.iter_mut().zip(MANIFEST_COLUMNS) {
            *slot = column(name).ok_or_else(|| bad(1, format!("missing column `{name}`")))?;
        }
        let camera_index: Vec<Option<usize>> = CAMERA_COLUMNS.iter().map(|c| column(c)).collect();
        let camera_index: Option<Vec<usize>> = match camera_index.iter().flatten().count() {
            0 => None,
            4 => Some(camera_index.into_iter().flatten().collect()),
            _ => {
                return Err(bad(
                    1,
                    format!("camera columns come together: {} (or none)", CAMERA_COLUMNS.join(",")),
                ))
            }
        };
        let base = path.parent().unwrap_or(Path::new("."));
        let mut frames = Vec::new();
        let mut seen: HashMap<PathBuf, usize> = HashMap::new();
        for (k, record) in reader.records().enumerate() {
            let line = k + 2;
            let record = record.map_err(|e| csv_error(path, e))?;
            let field = |c: usize| record.get(index[c]).unwrap_or("").to_string();
            let (depth, mask) = (field(0), field(1));
            if depth.is_empty() {
                return Err(bad(line, "empty `depth`".into()));
            }
            let depth = base.join(depth);
            let mask = (!mask.is_empty()).then(|| base.join(mask));
            for file in std::iter::once(&depth).chain(mask.as_ref()) {
                if !file.is_file() {
                    return Err(bad(line, format!("file {} does not exist", file.display())));
                }
            }
            if let Some(first) = seen.insert(depth.clone(), line) {
                return Err(bad(
                    line,
                    format!("{} is listed again (first on line {first})", depth.display()),
                ));
            }
            let scale_text = field(5);
            let depth_scale_mm =
                scale_text.parse::<f32>().ok().filter(|s| s.is_finite() && *s > 0.0).ok_or_else(
                    || bad(line, format!("depth_scale_mm `{scale_text}` is not a positive number")),
                )?;
            let (item, category) = (field(2), field(3));
            if item.is_empty() || category.is_empty() {
                return Err(bad(line, "`item` and `category` must not be empty".into()));
            }
            let camera = match &camera_index {
                None => None,
                Some(cols) => {
                    let texts: Vec<String> =
                        cols.iter().map(|&c| record.get(c).unwrap_or("").to_string()).collect();
                    camera_of(&texts).map_err(|what| bad(line, what))?
                }
            };
            frames.push(ManifestFrame {
                depth,
                mask,
                item,
                category,
                sensor: field(4),
                depth_scale_mm,
                camera,
            });
        }
        if frames.is_empty() {
            return Err(Error::input(format!("manifest {} lists no frame", path.display())));
        }
        let manifest = Manifest { frames };
        for (category, items) in manifest.items_per_category() {
            if items.len() < 2 {
                return Err(Error::input(format!(
                    "manifest {}: category `{category}` has only one item ({}); folds split by item need at least two",
                    path.display(),
                    items.iter().next().map_or("", |s| s.as_str())
                )));
            }
        }
        Ok(manifest)
    }

    /// The distinct items of each category.
    pub fn items_per_category(&self) -> BTreeMap<&str, BTreeSet<&String>> {
        let mut out: BTreeMap<&str, BTreeSet<&String>> = BTreeMap::new();
        for f in &self.frames {
            out.entry(f.category.as_str()).or_default().insert(&f.item);
        }
        out
    }

    /// The categories, sorted.
    pub fn labels(&self) -> Vec<String> {
        self.items_per_category().keys().map(|s| s.to_string()).collect()
    }

    /// Writes the manifest atomically, paths relative to `path`'s folder where they lie
    /// below it.
    pub fn write(&self, path: &Path) -> Result<()> {
        let base = path.parent().unwrap_or(Path::new("."));
        let rel = |p: &Path| p.strip_prefix(base).unwrap_or(p).to_string_lossy().into_owned();
        let mut w = csv::Writer::from_writer(Vec::new());
        let io = |e: csv::Error| csv_error(path, e);
        let with_camera = self.frames.iter().any(|f| f.camera.is_some());
        let mut header: Vec<&str> = MANIFEST_COLUMNS.to_vec();
        if with_camera {
            header.extend(CAMERA_COLUMNS);
        }
        w.write_record(&header).map_err(io)?;
        for f in &self.frames {
            let mask = f.mask.as_deref().map(rel).unwrap_or_default();
            let scale = f.depth_scale_mm.to_string();
            let mut row = vec![
                rel(&f.depth),
                mask,
                f.item.clone(),
                f.category.clone(),
                f.sensor.clone(),
                scale,
            ];
            if with_camera {
                match &f.camera {
                    Some(c) => row.extend([c.fx, c.fy, c.cx, c.cy].map(|v| v.to_string())),
                    None => row.extend(std::iter::repeat_n(String::new(), 4)),
                }
            }
            w.write_record(&row).map_err(io)?;
        }
        let bytes = w.into_inner().map_err(|e| Error::io(path, e.into_error()))?;
        write_atomic(path, |out| out.write_all(&bytes))
    }
}

/// One row's camera from its `fx,fy,cx,cy` fields: all empty = not stated; otherwise all
/// four finite numbers with positive focal lengths.
fn camera_of(texts: &[String]) -> std::result::Result<Option<Intrinsics>, String> {
    if texts.iter().all(|t| t.is_empty()) {
        return Ok(None);
    }
    let mut v = [0.0f64; 4];
    for ((slot, text), name) in v.iter_mut().zip(texts).zip(CAMERA_COLUMNS) {
        *slot = text.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| {
            format!("camera `{name}` `{text}` is not a number (give all four or none)")
        })?;
    }
    if v[0] <= 0.0 || v[1] <= 0.0 {
        return Err(format!("camera fx {} fy {} must be positive", v[0], v[1]));
    }
    Ok(Some(Intrinsics { fx: v[0], fy: v[1], cx: v[2], cy: v[3] }))
}

fn csv_error(path: &Path, e: csv::Error) -> Error {
    let text = e.to_string();
    match e.into_kind() {
        csv::ErrorKind::Io(io) => Error::io(path, io),
        _ => Error::decoding(path, format!("bad CSV: {text}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dataset(rows: &[&str]) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        for name in ["a.png", "b.png", "c.png", "d.png", "m.png"] {
            std::fs::write(dir.path().join(name), b"x").unwrap();
        }
        let path = dir.path().join("manifest.csv");
        let mut text = String::from("depth,mask,item,category,sensor,depth_scale_mm\n");
        for r in rows {
            text.push_str(r);
            text.push('\n');
        }
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    const GOOD: [&str; 4] = [
        "a.png,m.png,i1,towel,stereo,0.1",
        "b.png,,i2,towel,stereo,0.1",
        "c.png,,i3,jeans,xtion,1",
        "d.png,,i4,jeans,xtion,1",
    ];

    #[test]
    fn reads_resolves_paths_and_round_trips() {
        let (dir, path) = dataset(&GOOD);
        let m = Manifest::read(&path).unwrap();
        assert_eq!(m.frames.len(), 4);
        assert_eq!(m.frames[0].depth, dir.path().join("a.png"));
        assert_eq!(m.frames[0].mask, Some(dir.path().join("m.png")));
        assert_eq!(m.frames[1].mask, None);
        assert_eq!(m.frames[0].depth_scale_mm, 0.1);
        assert_eq!(m.labels(), vec!["jeans", "towel"]);
        let again = dir.path().join("again.csv");
        m.write(&again).unwrap();
        assert_eq!(Manifest::read(&again).unwrap(), m);
        let text = std::fs::read_to_string(&again).unwrap();
        assert!(text.starts_with("depth,mask,item,category,sensor,depth_scale_mm\na.png,m.png,"));
    }

    fn error_of(rows: &[&str], header: Option<&str>) -> String {
        let (_dir, path) = dataset(rows);
        if let Some(h) = header {
            let text = std::fs::read_to_string(&path).unwrap();
            let body = text.split_once('\n').unwrap().1.to_string();
            std::fs::write(&path, format!("{h}\n{body}")).unwrap();
        }
        let e = Manifest::read(&path).unwrap_err().to_string();
        assert!(!e.contains('\n'), "{e}");
        e
    }

    #[test]
    fn clear_errors() {
        let missing = error_of(&[GOOD[0], GOOD[1], "zz.png,,i3,jeans,xtion,1", GOOD[3]], None);
        assert!(
            missing.contains("line 4")
                && missing.contains("zz.png")
                && missing.contains("does not exist"),
            "{missing}"
        );
        let dup =
            error_of(&[GOOD[0], GOOD[1], GOOD[2], GOOD[3], "a.png,,i9,towel,stereo,0.1"], None);
        assert!(dup.contains("line 6") && dup.contains("first on line 2"), "{dup}");
        let one = error_of(&[GOOD[0], GOOD[1], GOOD[2], "d.png,,i3,jeans,xtion,1"], None);
        assert!(one.contains("category `jeans` has only one item"), "{one}");
        let unknown =
            error_of(&GOOD, Some("depth,mask,item,category,sensor,depth_scale_mm,colour"));
        assert!(unknown.contains("unknown column `colour`"), "{unknown}");
        let absent = error_of(&GOOD, Some("depth,mask,item,category,depth_scale_mm"));
        assert!(absent.contains("missing column `sensor`"), "{absent}");
        let scale = error_of(&[GOOD[0], GOOD[1], GOOD[2], "d.png,,i4,jeans,xtion,-2"], None);
        assert!(scale.contains("line 5") && scale.contains("not a positive number"), "{scale}");
        assert!(error_of(&[], None).contains("lists no frame"));
    }

    #[test]
    fn camera_columns_are_read_written_and_checked() {
        let (dir, path) = dataset(&[]);
        let text = "depth,mask,item,category,sensor,depth_scale_mm,fx,fy,cx,cy\n\
                    a.png,,i1,towel,s,0.1,1000,1001.5,319.5,239.5\n\
                    b.png,,i2,towel,s,0.1,,,,\n\
                    c.png,,i3,jeans,s,0.1,500,500,160,120\n\
                    d.png,,i4,jeans,s,0.1,500,500,160,120\n";
        std::fs::write(&path, text).unwrap();
        let m = Manifest::read(&path).unwrap();
        assert_eq!(
            m.frames[0].camera,
            Some(Intrinsics { fx: 1000.0, fy: 1001.5, cx: 319.5, cy: 239.5 })
        );
        assert_eq!(m.frames[1].camera, None);
        let again = dir.path().join("again.csv");
        m.write(&again).unwrap();
        assert_eq!(Manifest::read(&again).unwrap(), m);
        assert!(std::fs::read_to_string(&again).unwrap().starts_with(
            "depth,mask,item,category,sensor,depth_scale_mm,fx,fy,cx,cy\na.png,,i1,towel,s,0.1,1000,1001.5,319.5,239.5\nb.png,,i2,towel,s,0.1,,,,\n"
        ));
        // Without any camera the file keeps the six columns.
        let plain = Manifest {
            frames: m.frames.iter().map(|f| ManifestFrame { camera: None, ..f.clone() }).collect(),
        };
        plain.write(&again).unwrap();
        assert!(std::fs::read_to_string(&again)
            .unwrap()
            .starts_with("depth,mask,item,category,sensor,depth_scale_mm\n"));

        let some = error_of(&GOOD, Some("depth,mask,item,category,sensor,depth_scale_mm,fx,fy"));
        assert!(some.contains("camera columns come together"), "{some}");
        let h = "depth,mask,item,category,sensor,depth_scale_mm,fx,fy,cx,cy";
        let rows = |r: &str| {
            let (_dir, path) = dataset(&[]);
            std::fs::write(&path, format!("{h}\n{r}\nb.png,,i2,towel,s,1,,,,\nc.png,,i3,jeans,s,1,,,,\nd.png,,i4,jeans,s,1,,,,\n")).unwrap();
            let e = Manifest::read(&path).unwrap_err().to_string();
            assert!(!e.contains('\n'), "{e}");
            e
        };
        let partial = rows("a.png,,i1,towel,s,1,500,,160,120");
        assert!(partial.contains("line 2") && partial.contains("`fy`"), "{partial}");
        let negative = rows("a.png,,i1,towel,s,1,-500,500,160,120");
        assert!(negative.contains("line 2") && negative.contains("must be positive"), "{negative}");
    }

    #[test]
    fn any_label_set_and_column_order_work() {
        let (_dir, path) = dataset(&[]);
        let text = "category,item,depth,mask,sensor,depth_scale_mm\nsock,s1,a.png,,x,1\nsock,s2,b.png,,x,1\nhat,h1,c.png,,x,1\nhat,h2,d.png,,x,1\n";
        std::fs::write(&path, text).unwrap();
        assert_eq!(Manifest::read(&path).unwrap().labels(), vec!["hat", "sock"]);
    }
}
