//! Hard-assignment bag of features (BoF): each descriptor votes for its nearest atom.
//!
//! This is the encoding of the FINDDD baseline (Ramisa et al. 2013, paper V-A: FINDDD + BoF)
//! and of the paper's "BSP + BoF" comparison. The histogram is normalised so that frames
//! with different numbers of descriptors compare; a frame with no descriptors encodes as all
//! zeros.

use serde::{Deserialize, Serialize};

use super::kmeans::{check_descriptors, Codebook};
use super::nearest::AtomTable;
use crate::error::Result;

/// Normalisation of a BoF histogram.
///
/// The default is L1: the histogram becomes the fraction of the frame's descriptors that
/// fall on each atom (the classic bag-of-words term frequency), independent of how many
/// descriptors the garment produced. Neither the paper nor the notes name one for FINDDD's
/// BoF; L2 matches the LLC branch's normalisation when that comparison is wanted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum BofNorm {
    /// Divide by the sum of counts (the number of descriptors).
    #[default]
    L1,
    /// Divide by the Euclidean norm of the counts.
    L2,
}

/// Counts of descriptors (row-major, `codebook.dim()` values each) per nearest atom; ties go
/// to the lowest atom index.
///
/// Errors: [`Error::Input`](crate::error::Error::Input) when the length is not a multiple of
/// the codebook's dimension or a value is NaN or infinite.
pub fn bof_histogram(codebook: &Codebook, descriptors: &[f32]) -> Result<Vec<u64>> {
    let dim = codebook.dim();
    check_descriptors(descriptors, dim, "bag of features")?;
    let mut counts = vec![0u64; codebook.k()];
    for (j, _) in AtomTable::new(codebook.atoms(), dim).nearest(descriptors) {
        counts[j] += 1;
    }
    Ok(counts)
}

/// The normalised hard-assignment histogram of a frame's descriptors: K values. No
/// descriptors: all zeros.
///
/// Errors: as [`bof_histogram`].
///
/// ```
/// use clothsort::encoding::{bof_encode, BofNorm, Codebook};
/// let codebook = Codebook::new(1, vec![0.0, 10.0], vec![1, 1])?;
/// let histogram = bof_encode(&codebook, &[1.0, 2.0, 9.0, -3.0], BofNorm::L1)?;
/// assert_eq!(histogram, vec![0.75, 0.25]);
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn bof_encode(codebook: &Codebook, descriptors: &[f32], norm: BofNorm) -> Result<Vec<f32>> {
    let counts = bof_histogram(codebook, descriptors)?;
    let total = match norm {
        BofNorm::L1 => counts.iter().sum::<u64>() as f64,
        BofNorm::L2 => counts.iter().map(|&c| (c as f64).powi(2)).sum::<f64>().sqrt(),
    };
    if total == 0.0 {
        return Ok(vec![0.0; counts.len()]);
    }
    Ok(counts.iter().map(|&c| (c as f64 / total) as f32).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    /// Atoms at (0, 0), (4, 0), (0, 4) in 2-D.
    fn triangle() -> Codebook {
        Codebook::new(2, vec![0.0, 0.0, 4.0, 0.0, 0.0, 4.0], vec![1, 1, 1]).unwrap()
    }

    #[test]
    fn counts_are_exact_on_a_hand_made_case() {
        let descriptors = [
            0.5, 0.5, // atom 0
            3.0, 0.5, // atom 1
            4.5, -1.0, // atom 1
            0.0, 3.9, // atom 2
            2.0, 0.0, // tie between atoms 0 and 1: lowest index, 0
            -1.0, -1.0, // atom 0
        ];
        let codebook = triangle();
        assert_eq!(bof_histogram(&codebook, &descriptors).unwrap(), vec![3, 2, 1]);
        let l1 = bof_encode(&codebook, &descriptors, BofNorm::L1).unwrap();
        assert_eq!(l1, vec![0.5, 2.0 / 6.0, 1.0 / 6.0]);
        let l2 = bof_encode(&codebook, &descriptors, BofNorm::L2).unwrap();
        let norm = 14f64.sqrt();
        let expected: Vec<f32> = [3.0, 2.0, 1.0].iter().map(|c| (c / norm) as f32).collect();
        assert_eq!(l2, expected);
    }

    #[test]
    fn counts_do_not_depend_on_the_thread_count() {
        // Many descriptors in a repeating pattern: exact counts known.
        let pattern = [0.1f32, 0.2, 3.8, 0.1, 0.3, 3.5, 3.9, 0.0];
        let descriptors: Vec<f32> =
            pattern.iter().copied().cycle().take(pattern.len() * 1000).collect();
        let codebook = triangle();
        let on = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| bof_histogram(&codebook, &descriptors).unwrap())
        };
        assert_eq!(on(1), vec![1000, 2000, 1000]);
        assert_eq!(on(2), vec![1000, 2000, 1000]);
    }

    #[test]
    fn counts_are_those_of_the_full_scan() {
        use crate::encoding::kmeans::{nearest_atom, tests::normal};
        use kernels_ref::rng::SplitMix64;
        for (k, dim, scale) in [(64, 25, 1.0), (512, 208, 1e-3), (32, 7, 1e3)] {
            let mut rng = SplitMix64::new(k as u64);
            let mut values = |n: usize| -> Vec<f32> {
                (0..n).map(|_| (scale * normal(&mut rng)) as f32).collect()
            };
            let codebook = Codebook::new(dim, values(k * dim), vec![1; k]).unwrap();
            let descriptors = values(700 * dim);
            let mut expected = vec![0u64; k];
            for x in descriptors.chunks_exact(dim) {
                expected[nearest_atom(codebook.atoms(), dim, x).0] += 1;
            }
            assert_eq!(bof_histogram(&codebook, &descriptors).unwrap(), expected);
        }
    }

    #[test]
    fn empty_frame_and_bad_input() {
        let codebook = triangle();
        assert_eq!(bof_encode(&codebook, &[], BofNorm::L2).unwrap(), vec![0.0; 3]);
        let odd = bof_encode(&codebook, &[0.0; 3], BofNorm::L1);
        assert!(matches!(odd, Err(Error::Input { .. })));
        let nan = bof_encode(&codebook, &[0.0, f32::NAN], BofNorm::L1);
        assert!(matches!(nan, Err(Error::Input { .. })));
        assert_eq!(BofNorm::default(), BofNorm::L1);
    }
}
