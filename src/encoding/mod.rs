//! Encoding stage: from a frame's local descriptors to one fixed-length vector.
//!
//! Local descriptors (25-value BSP patches, paper III-D-1; 208-value FINDDD for the
//! baseline) arrive as a flat row-major `&[f32]` with a known dimension. The stage has two
//! halves:
//!
//! - **Training** ([`kmeans`]): [`sample_descriptors`] draws about 1e5 rows from the
//!   *training* frames only, and [`fit_codebook`] clusters them into K atoms (256 for BSP)
//!   by k-means++ and Lloyd iterations. The [`Codebook`] keeps each atom's population n_j,
//!   which the weighted LLC needs.
//! - **Encoding**: [`llc_encode`] ([`llc`]) gives the paper's weighted LLC code with sum
//!   pooling and L2 normalisation (K dims); [`bof_encode`] ([`bof`]) gives the
//!   hard-assignment bag of features used by the FINDDD baseline.
//!
//! Both encoders (and k-means) find nearest atoms with [`nearest::AtomTable`]: a matrix
//! product screens the atoms, and the exact kernel decides among the few left, so that the
//! results are those of a scan over all atoms, bit for bit.
//!
//! Everything is deterministic for a given seed and independent of the number of rayon
//! threads: parallel work is split into fixed blocks of rows and their partial sums are
//! added in block order.
//!
//! ```
//! use clothsort::encoding::{fit_codebook, llc_encode, KMeansParams, LlcParams};
//! // 40 one-dimensional descriptors: four groups around 0, 1, 2 and 3.
//! let descriptors: Vec<f32> = (0..40).map(|i| (i % 4) as f32 + 0.01 * (i / 4) as f32).collect();
//! let codebook = fit_codebook(&KMeansParams::new(4).seed(1).check()?, &descriptors, 1)?;
//! assert_eq!(codebook.populations(), &[10, 10, 10, 10]);
//! let params = LlcParams::new().neighbours(2).check()?;
//! let frame_code = llc_encode(&params, &codebook, &descriptors[..8])?;
//! assert_eq!(frame_code.len(), 4);
//! # Ok::<(), clothsort::error::Error>(())
//! ```

pub mod bof;
pub mod kmeans;
pub mod llc;
pub mod nearest;

pub use bof::{bof_encode, bof_histogram, BofNorm};
pub use kmeans::{
    fit_codebook, sample_descriptors, CheckedKMeansParams, Codebook, KMeansParams,
    PAPER_SAMPLE_SIZE,
};
pub use llc::{
    atom_weights, llc_code, llc_encode, AtomWeighting, CheckedLlcParams, LlcCode, LlcParams,
    AUTHORS_CODE_SIGMA, PAPER_SIGMA,
};
