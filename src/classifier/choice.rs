//! Picking a classifier by name (`--classifier svm-rbf|svm-linear|rf|gp-rbf|gp-linear`) with
//! its settings, and the trained result as one serialisable value.

use super::forest::{self, MaxFeatures, RandomForest, RandomForestParams};
use super::gp::{self, GpClassifier, GpKernel, GpParams};
use super::svm::{self, BlockKernel, BlockRbfSvm, Kernel, Multiclass, SvmModel, SvmParams};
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

/// How the RBF SVM combines the blocks of a fused vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Fusion {
    /// One RBF on the concatenated (min-max scaled) vector, gamma = `gamma` or 10 / D: the
    /// paper's. What model files written before 2026-12-22 hold.
    Concatenate,
    /// The weighted average of one RBF per block, each block's width set by its own spread
    /// on the training rows ([`svm::BlockKernel`], where the reasons are given).
    AverageKernels {
        /// `gamma_b = width / (mean squared distance of block b)`.
        width: f64,
        /// A weight per block (all 1 when absent).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        weights: Option<Vec<f64>>,
    },
}

impl Fusion {
    /// The default: every block's kernel at width 1, equal weights.
    pub fn average() -> Fusion {
        Fusion::AverageKernels { width: 1.0, weights: None }
    }

    /// What a model file without the field was trained with.
    fn concatenate() -> Fusion {
        Fusion::Concatenate
    }

    /// `average` or `concat`, as `--fusion` spells it.
    pub fn name(&self) -> &'static str {
        match self {
            Fusion::Concatenate => "concat",
            Fusion::AverageKernels { .. } => "average",
        }
    }
}

/// A classifier and its settings, as the command line gives them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassifierSettings {
    pub kind: ClassifierKind,
    /// SVM cost.
    pub c: f64,
    /// RBF SVM gamma of the concatenated vector; `None` = 10 / D (the paper) with
    /// [`Fusion::Concatenate`], the data's widths with [`Fusion::AverageKernels`]. A gamma
    /// makes the RBF SVM concatenate whatever `fusion` says.
    pub gamma: Option<f64>,
    /// How the RBF SVM combines the blocks (the other classifiers read the vector as is).
    #[serde(default = "Fusion::concatenate")]
    pub fusion: Fusion,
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
    /// SVM RBF, C = 10 (the paper's), one-versus-one as libsvm runs it, on the average of
    /// the blocks' kernels ([`Fusion::average`]; the paper's concatenation with gamma = 10 / D
    /// is [`Fusion::Concatenate`]).
    fn default() -> Self {
        ClassifierSettings {
            kind: ClassifierKind::SvmRbf,
            c: 10.0,
            gamma: None,
            fusion: Fusion::average(),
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
    /// An RBF SVM on the average of the blocks' kernels.
    BlockSvm(BlockRbfSvm),
    Forest(RandomForest),
    Gp(GpClassifier),
}

impl Classifier for TrainedClassifier {
    fn n_classes(&self) -> usize {
        match self {
            TrainedClassifier::Svm(m) => m.n_classes(),
            TrainedClassifier::BlockSvm(m) => m.n_classes(),
            TrainedClassifier::Forest(m) => m.n_classes(),
            TrainedClassifier::Gp(m) => m.n_classes(),
        }
    }

    fn scores(&self, x: &[f64]) -> Vec<f64> {
        match self {
            TrainedClassifier::Svm(m) => m.scores(x),
            TrainedClassifier::BlockSvm(m) => m.scores(x),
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
            return Err(Error::parameter("`trees` must be at least 1"));
        }
        if let Fusion::AverageKernels { width, weights } = &self.fusion {
            svm::check_block_kernel(weights.as_deref(), *width)?;
        }
        if let Some(t) = &self.tune {
            t.check()?;
            if !matches!(self.kind, ClassifierKind::SvmRbf | ClassifierKind::SvmLinear) {
                return Err(Error::parameter(format!(
                    "`tune` chooses SVM parameters (svm-rbf, svm-linear), not {}'s",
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

    /// Whether this is an RBF SVM on the average of the blocks' kernels: svm-rbf with
    /// [`Fusion::AverageKernels`] and no fixed `gamma` (a gamma names the concatenated
    /// kernel's width).
    pub fn averages_kernels(&self) -> bool {
        self.kind == ClassifierKind::SvmRbf
            && self.gamma.is_none()
            && matches!(self.fusion, Fusion::AverageKernels { .. })
    }

    /// Trains the chosen classifier on `x`, whose blocks have `lengths` columns each, labels
    /// `y` in `0..n_classes`.
    pub fn fit(
        &self,
        x: &Samples,
        lengths: &[usize],
        y: &[usize],
        n_classes: usize,
    ) -> Result<TrainedClassifier> {
        Ok(match (self.kind, &self.fusion) {
            (ClassifierKind::SvmRbf, Fusion::AverageKernels { width, weights })
                if self.gamma.is_none() =>
            {
                let kernel = BlockKernel {
                    lengths: lengths.to_vec(),
                    weights: weights.clone().unwrap_or_else(|| vec![1.0; lengths.len()]),
                    width: *width,
                };
                if lengths.len() == 1 {
                    // One block: a plain RBF at the block's width (libsvm's solver and cache).
                    let gamma = svm::block_gammas(x, &kernel.ranges(), *width)[0];
                    let gamma = if gamma > 0.0 { gamma } else { 1.0 / x.cols().max(1) as f64 };
                    let p = SvmParams::new()
                        .c(self.c)
                        .kernel(Kernel::rbf(gamma))
                        .multiclass(self.multiclass)
                        .check()?;
                    TrainedClassifier::Svm(svm::fit(&p, x, y, n_classes)?)
                } else {
                    let p = SvmParams::new().c(self.c).multiclass(self.multiclass).check()?;
                    TrainedClassifier::BlockSvm(svm::fit_block_rbf(&p, &kernel, x, y, n_classes)?)
                }
            }
            (ClassifierKind::SvmRbf | ClassifierKind::SvmLinear, _) => {
                TrainedClassifier::Svm(svm::fit(&self.svm_params(x.cols())?, x, y, n_classes)?)
            }
            (ClassifierKind::Rf, _) => {
                let p = RandomForestParams::new()
                    .n_trees(self.trees)
                    .max_features(MaxFeatures::Fraction(0.2))
                    .seed(self.seed)
                    .check()?;
                TrainedClassifier::Forest(forest::fit(&p, x, y, n_classes)?)
            }
            (ClassifierKind::GpRbf | ClassifierKind::GpLinear, _) => {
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
