//! Which evaluations the paper's tables and codebook curve need, and the paper's own figures
//! to print beside ours.

use crate::classifier::choice::{ClassifierKind, ClassifierSettings, Fusion};
use crate::eval::RowSettings;
use crate::fusion::{BlockSet, BspEncoding, CodebookSettings, FINDDD_ATOMS};

/// One evaluation of the plan, on one sensor's frames.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedRow {
    /// Stable name, also the cache folder's prefix: e.g. `L-S-T-B_svm-rbf_b256llc`.
    pub id: String,
    pub sensor: String,
    pub settings: RowSettings,
}

/// The row of a table: what it is called and which evaluation fills it.
#[derive(Clone, Debug, PartialEq)]
pub struct TableLine {
    pub label: String,
    pub id: String,
    /// The paper's accuracy (%) for this line (robot head; Table III gives both sensors).
    pub paper: Option<f64>,
}

/// A line of Table III: one evaluation per sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorLine {
    pub label: String,
    pub id: String,
    /// The paper's (Asus Xtion, robot head) accuracies (%).
    pub paper: (f64, f64),
}

/// One point of the codebook-size curve.
#[derive(Clone, Debug, PartialEq)]
pub struct CurvePoint {
    pub series: &'static str,
    pub atoms: usize,
    pub id: String,
}

/// Every evaluation and where each goes.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The sensor of Tables I and II and of the curve: `stereo` (the robot head) when the
    /// manifest has it, else its first sensor.
    pub primary: String,
    /// Every sensor in the manifest, in order of first appearance.
    pub sensors: Vec<String>,
    pub table1: Vec<TableLine>,
    pub table2: Vec<TableLine>,
    pub table3: Vec<SensorLine>,
    pub curve: Vec<CurvePoint>,
    pub rows: Vec<PlannedRow>,
    pub curve_atoms: Vec<usize>,
}

/// The codebook sizes of the curve (the paper's Fig. 6).
pub const CURVE_ATOMS: [usize; 5] = [32, 64, 128, 256, 512];

/// The codebook sizes a plan uses.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanAtoms {
    /// BSP codebook of every row but the curve's (the paper: 256).
    pub bsp: usize,
    /// FINDDD codebook likewise (the paper: 512).
    pub finddd: usize,
    /// The curve's sizes.
    pub curve: Vec<usize>,
}

impl Default for PlanAtoms {
    fn default() -> Self {
        PlanAtoms { bsp: 256, finddd: FINDDD_ATOMS, curve: CURVE_ATOMS.to_vec() }
    }
}

/// The paper's per-class L-S-T-B accuracies (%) on the robot head, by our category names.
pub const PAPER_LSTB_PER_CLASS: [(&str, f64); 5] =
    [("tshirt", 89.2), ("shirt", 70.0), ("sweater", 80.8), ("jeans", 87.0), ("towel", 88.8)];

/// How a line's evaluation is set up.
struct Spec {
    blocks: &'static str,
    classifier: ClassifierKind,
    bsp_atoms: usize,
    encoding: BspEncoding,
    finddd_atoms: usize,
    /// One RBF on the concatenated vector (the paper's fusion) instead of the default.
    concatenated: bool,
}

impl Spec {
    fn new(blocks: &'static str, classifier: ClassifierKind, atoms: &PlanAtoms) -> Spec {
        Spec {
            blocks,
            classifier,
            bsp_atoms: atoms.bsp,
            encoding: BspEncoding::Llc,
            finddd_atoms: atoms.finddd,
            concatenated: false,
        }
    }

    fn concatenated(mut self) -> Spec {
        self.concatenated = true;
        self
    }

    fn bsp(mut self, atoms: usize, encoding: BspEncoding) -> Spec {
        (self.bsp_atoms, self.encoding) = (atoms, encoding);
        self
    }

    fn finddd(mut self, atoms: usize) -> Spec {
        self.finddd_atoms = atoms;
        self
    }

    fn settings(&self, base: &RowSettings) -> RowSettings {
        let blocks: BlockSet = self.blocks.parse().expect("the plan's block sets are valid");
        let mut classifier =
            ClassifierSettings { kind: self.classifier, ..base.classifier.clone() };
        // `--tune` chooses SVM parameters; the forest and GP rows run as given.
        if !matches!(self.classifier, ClassifierKind::SvmRbf | ClassifierKind::SvmLinear) {
            classifier.tune = None;
        }
        if self.concatenated {
            classifier.fusion = Fusion::Concatenate;
        }
        let codebook = CodebookSettings {
            atoms: self.bsp_atoms,
            encoding: self.encoding,
            finddd_atoms: self.finddd_atoms,
            ..base.codebook.clone()
        };
        RowSettings { blocks, classifier, codebook }
    }

    /// The id names only what the blocks use, so equal evaluations get equal ids.
    fn id(&self) -> String {
        let blocks: BlockSet = self.blocks.parse().expect("the plan's block sets are valid");
        let mut id = format!("{}_{}", blocks.name(), self.classifier.name());
        if self.blocks.contains('B') {
            let enc = if self.encoding == BspEncoding::Llc { "llc" } else { "bof" };
            id += &format!("_b{}{enc}", self.bsp_atoms);
        }
        if self.blocks.contains('F') {
            id += &format!("_f{}", self.finddd_atoms);
        }
        if self.concatenated {
            id += "_concat";
        }
        id
    }
}

impl Plan {
    /// The plan for `sensors` (manifest order); `base` gives the classifier and codebook
    /// settings every row starts from (SVM cost, trees, codebook sample, LLC).
    pub fn new(sensors: &[String], base: &RowSettings, atoms: &PlanAtoms) -> Plan {
        use ClassifierKind::*;
        let spec = |blocks, classifier| Spec::new(blocks, classifier, atoms);
        let primary = sensors
            .iter()
            .find(|s| s.as_str() == "stereo")
            .or(sensors.first())
            .cloned()
            .unwrap_or_default();
        let mut plan = Plan {
            primary: primary.clone(),
            sensors: sensors.to_vec(),
            table1: Vec::new(),
            table2: Vec::new(),
            table3: Vec::new(),
            curve: Vec::new(),
            rows: Vec::new(),
            curve_atoms: atoms.curve.clone(),
        };
        let add = |plan: &mut Plan, spec: &Spec, sensor: &str| -> String {
            let id = spec.id();
            if !plan.rows.iter().any(|r| r.id == id && r.sensor == sensor) {
                let settings = spec.settings(base);
                plan.rows.push(PlannedRow { id: id.clone(), sensor: sensor.to_string(), settings });
            }
            id
        };
        let line = |label: &str, id: String, paper: Option<f64>| TableLine {
            label: label.to_string(),
            id,
            paper,
        };
        let per_feature = [
            ("BSP+LLC", spec("B", SvmRbf), 52.2, 72.1),
            ("LBP", spec("L", SvmRbf), 56.4, 69.1),
            ("SI", spec("S", SvmRbf), 39.1, 54.2),
            ("TSD", spec("T", SvmRbf), 38.6, 50.3),
            ("L-S-T", spec("L,S,T", SvmRbf), 60.0, 77.5),
            ("L-S-T-B", spec("B,L,S,T", SvmRbf), 64.2, 83.2),
        ];
        for (label, spec, _, head) in &per_feature {
            let id = add(&mut plan, spec, &primary);
            plan.table1.push(line(label, id, Some(*head)));
        }
        // The paper's fusion (one RBF on the concatenation, gamma 10 / D) beside ours.
        let concatenated = [
            ("L-S-T, one RBF (paper)", spec("L,S,T", SvmRbf).concatenated(), 77.5),
            ("L-S-T-B, one RBF (paper)", spec("B,L,S,T", SvmRbf).concatenated(), 83.2),
        ];
        for (label, spec, head) in &concatenated {
            let id = add(&mut plan, spec, &primary);
            plan.table1.push(line(label, id, Some(*head)));
        }
        let classifiers = [
            ("FINDDD+BoF+SVM(linear)", spec("F", SvmLinear), 56.2),
            ("FINDDD+BoF+SVM(rbf)", spec("F", SvmRbf), 61.8),
            ("L-S-T-B+RF", spec("B,L,S,T", Rf), 72.0),
            ("L-S-T-B+GP(linear)", spec("B,L,S,T", GpLinear), 79.9),
            ("L-S-T-B+GP(rbf)", spec("B,L,S,T", GpRbf), 81.0),
            ("L-S-T-B+SVM(linear)", spec("B,L,S,T", SvmLinear), 80.23),
            ("L-S-T-B+SVM(rbf)", spec("B,L,S,T", SvmRbf), 83.2),
        ];
        for (label, spec, paper) in &classifiers {
            let id = add(&mut plan, spec, &primary);
            plan.table2.push(line(label, id, Some(*paper)));
        }
        let finddd = ("FINDDD+BoF", spec("F", SvmRbf), 47.0, 61.8);
        for (label, spec, xtion, head) in std::iter::once(&finddd).chain(&per_feature) {
            let mut id = String::new();
            for sensor in sensors {
                id = add(&mut plan, spec, sensor);
            }
            plan.table3.push(SensorLine { label: label.to_string(), id, paper: (*xtion, *head) });
        }
        for &k in &atoms.curve {
            let series: [(&'static str, Spec); 3] = [
                ("BSP+BoF", spec("B", SvmRbf).bsp(k, BspEncoding::Bof)),
                ("BSP+LLC", spec("B", SvmRbf).bsp(k, BspEncoding::Llc)),
                ("FINDDD+BoF", spec("F", SvmRbf).finddd(k)),
            ];
            for (name, spec) in &series {
                let id = add(&mut plan, spec, &primary);
                plan.curve.push(CurvePoint { series: name, atoms: k, id });
            }
        }
        plan
    }

    /// The planned evaluation `id` on `sensor`.
    pub fn row(&self, id: &str, sensor: &str) -> Option<&PlannedRow> {
        self.rows.iter().find(|r| r.id == id && r.sensor == sensor)
    }
}

/// The paper's name for a sensor's column, when it is one of the paper's two.
pub fn paper_sensor_name(sensor: &str) -> Option<&'static str> {
    match sensor {
        "stereo" => Some("robot head"),
        "xtion" => Some("Asus Xtion"),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classifier::choice::ClassifierKind;

    fn base() -> RowSettings {
        RowSettings {
            blocks: BlockSet::all(),
            classifier: ClassifierSettings::default(),
            codebook: CodebookSettings::default(),
        }
    }

    #[test]
    fn rows_are_shared_between_tables_and_named_by_what_they_use() {
        let sensors = ["stereo".to_string(), "xtion".to_string()];
        let plan = Plan::new(&sensors, &base(), &PlanAtoms::default());
        assert_eq!(plan.primary, "stereo");
        // Table I's L-S-T-B is Table II's last line and the curve's K = 256 LLC point.
        let lstb = &plan.table1[5].id;
        assert_eq!(lstb, "L-S-T-B_svm-rbf_b256llc");
        assert_eq!(&plan.table2[6].id, lstb);
        let llc256 = plan.curve.iter().find(|p| p.series == "BSP+LLC" && p.atoms == 256);
        assert_eq!(llc256.unwrap().id, plan.table1[0].id);
        assert_eq!(plan.table1[1].id, "L_svm-rbf", "LBP names no codebook");
        // Stereo: 6 + 2 (the paper's fusion) + 6 (Table II less its shared line) + 15 - 2
        // (curve points shared with Tables I and II) = 27; Xtion: Table III's 7 lines.
        let count = |s: &str| plan.rows.iter().filter(|r| r.sensor == s).count();
        assert_eq!((count("stereo"), count("xtion")), (27, 7));
        let concat = plan.row("L-S-T-B_svm-rbf_b256llc_concat", "stereo").unwrap();
        assert_eq!(concat.settings.classifier.fusion, Fusion::Concatenate);
        assert!(plan.row(lstb, "stereo").unwrap().settings.classifier.averages_kernels());
        let gp = plan.row("L-S-T-B_gp-rbf_b256llc", "stereo").unwrap();
        assert_eq!(gp.settings.classifier.kind, ClassifierKind::GpRbf);
        let f32_ = plan.row("F_svm-rbf_f32", "stereo").unwrap();
        assert_eq!(f32_.settings.codebook.finddd_atoms, 32);
    }

    #[test]
    fn a_manifest_without_stereo_uses_its_first_sensor() {
        let plan = Plan::new(&["kinect".to_string()], &base(), &PlanAtoms::default());
        assert_eq!(plan.primary, "kinect");
        assert!(plan.rows.iter().all(|r| r.sensor == "kinect"));
        assert_eq!(paper_sensor_name("kinect"), None);
    }
}
