//! Picking a classifier by name (`--classifier svm-rbf|svm-linear|rf|gp-rbf|gp-linear`) with
//! its settings, and the trained result as one serialisable value.

use super::forest::{self, MaxFeatures, RandomForest, RandomForestParams};
use super::gp::{self, GpClassifier, GpKernel, GpParams};
use super::svm::{self, Kernel, Multiclass, SvmModel, SvmParams};
use super::{Classifier, Samples};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The classifiers of the paper's Table II.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ClassifierKind {
    SvmRbf,
    SvmLinear,
    Rf,
    GpRbf,
    GpLinear,
}

impl ClassifierKind {
    pub const NAMES: [&'static str; 5] = ["svm-rbf", "svm-linear", "rf", "gp-rbf", "gp-linear"];

    pub fn name(self) -> &'static str {
        match self {
            ClassifierKind::SvmRbf => "svm-rbf",
            ClassifierKind::SvmLinear => "svm-linear",
            ClassifierKind::Rf => "rf",
            ClassifierKind::GpRbf => "gp-rbf",
            ClassifierKind::GpLinear => "gp-linear",
        }
    }
}

impl std::str::FromStr for ClassifierKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let all = [
            ClassifierKind::SvmRbf,
            ClassifierKind::SvmLinear,
            ClassifierKind::Rf,
            ClassifierKind::GpRbf,
            ClassifierKind::GpLinear,
        ];
        all.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            format!("unknown classifier `{s}` (expected {})", ClassifierKind::NAMES.join(", "))
        })
    }
}

/// A classifier and its settings, as the command line gives them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassifierSettings {
    pub kind: ClassifierKind,
    /// SVM cost.
    pub c: f64,
    /// RBF SVM gamma; `None` = 10 / D (the paper).
    pub gamma: Option<f64>,
    pub multiclass: Multiclass,
    /// Random forest size.
    pub trees: usize,
    /// Seed of the random forest.
    pub seed: u64,
    /// Model selection (`--tune`): C, gamma and block weights chosen by an inner
    /// cross-validation on the training rows ([`crate::tune`]). Absent: the settings as given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tune: Option<crate::tune::TuneSettings>,
}

impl Default for ClassifierSettings {
    /// The paper's choice: SVM RBF, C = 10, gamma = 10 / D; one-versus-one as libsvm runs it.
    fn default() -> Self {
        ClassifierSettings {
            kind: ClassifierKind::SvmRbf,
            c: 10.0,
            gamma: None,
            multiclass: Multiclass::Ovo,
            trees: 2000,
            seed: 0,
            tune: None,
        }
    }
}

/// A trained classifier of any kind.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum TrainedClassifier {
    Svm(SvmModel),
    Forest(RandomForest),
    Gp(GpClassifier),
}

impl Classifier for TrainedClassifier {
    fn n_classes(&self) -> usize {
        match self {
            TrainedClassifier::Svm(m) => m.n_classes(),
            TrainedClassifier::Forest(m) => m.n_classes(),
            TrainedClassifier::Gp(m) => m.n_classes(),
        }
    }

    fn scores(&self, x: &[f64]) -> Vec<f64> {
        match self {
            TrainedClassifier::Svm(m) => m.scores(x),
            TrainedClassifier::Forest(m) => m.scores(x),
            TrainedClassifier::Gp(m) => m.scores(x),
        }
    }
}

impl ClassifierSettings {
    /// Checks the settings once, before any work.
    pub fn check(&self) -> Result<()> {
        self.svm_params(1)?;
        if self.trees == 0 {
            return Err(Error::parameter("--trees must be at least 1"));
        }
        if let Some(t) = &self.tune {
            t.check()?;
            if !matches!(self.kind, ClassifierKind::SvmRbf | ClassifierKind::SvmLinear) {
                return Err(Error::parameter(format!(
                    "--tune chooses SVM parameters (svm-rbf, svm-linear), not {}'s",
                    self.kind.name()
                )));
            }
        }
        Ok(())
    }

    fn svm_params(&self, n_features: usize) -> Result<svm::CheckedSvmParams> {
        let kernel = match (self.kind, self.gamma) {
            (ClassifierKind::SvmLinear, _) => Kernel::Linear,
            (_, Some(g)) => Kernel::rbf(g),
            (_, None) => Kernel::rbf(10.0 / n_features.max(1) as f64),
        };
        SvmParams::new().c(self.c).kernel(kernel).multiclass(self.multiclass).check()
    }

    /// Trains the chosen classifier on `x`, labels `y` in `0..n_classes`.
    pub fn fit(&self, x: &Samples, y: &[usize], n_classes: usize) -> Result<TrainedClassifier> {
        Ok(match self.kind {
            ClassifierKind::SvmRbf | ClassifierKind::SvmLinear => {
                TrainedClassifier::Svm(svm::fit(&self.svm_params(x.cols())?, x, y, n_classes)?)
            }
            ClassifierKind::Rf => {
                let p = RandomForestParams::new()
                    .n_trees(self.trees)
                    .max_features(MaxFeatures::Fraction(0.2))
                    .seed(self.seed)
                    .check()?;
                TrainedClassifier::Forest(forest::fit(&p, x, y, n_classes)?)
            }
            ClassifierKind::GpRbf | ClassifierKind::GpLinear => {
                let kernel = if self.kind == ClassifierKind::GpRbf {
                    GpKernel::Rbf
                } else {
                    GpKernel::Linear
                };
                let p = GpParams::new().kernel(kernel).check()?;
                TrainedClassifier::Gp(gp::fit(&p, x, y, n_classes)?)
            }
        })
    }
}
