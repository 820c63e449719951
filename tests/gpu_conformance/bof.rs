//! bof.wgsl against `clothsort::encoding::{bof_histogram, bof_encode}`.

use crate::llc::{blob_descriptors, fitted_codebook};
use crate::support::{agreement, engine_or_skip, l1, HISTOGRAM_L1};
use clothsort::encoding::{bof_encode, bof_histogram, BofNorm, Codebook};
use clothsort::error::Error;
use clothsort::gpu::{bof, llc};

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn bof_matches_cpu_on_fitted_codebooks() {
    let Some(engine) = engine_or_skip() else { return };
    // 25-d BSP descriptors and 208-d FINDDD-like ones (K = 512 in the paper).
    for (k_atoms, dim) in [(32, 25), (256, 25), (512, 25), (512, 208)] {
        let codebook = fitted_codebook(k_atoms, dim);
        let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
        let frame = blob_descriptors(2000, dim, 11, 300 + k_atoms as u64);
        let gpu = bof::histogram(&engine, &gpu_codebook, &frame).unwrap();
        let cpu = bof_histogram(&codebook, &frame).unwrap();
        println!("bof K={k_atoms} dim={dim}: counts agreement {}", agreement(&gpu, &cpu));
        assert_eq!(gpu, cpu, "K={k_atoms} dim={dim}: counts differ");
        for norm in [BofNorm::L1, BofNorm::L2] {
            let gpu = bof::encode(&engine, &gpu_codebook, &frame, norm).unwrap();
            let cpu = bof_encode(&codebook, &frame, norm).unwrap();
            let distance = l1(&gpu, &cpu);
            println!(
                "bof K={k_atoms} dim={dim} {norm:?}: L1 {distance:.2e}, max |diff| {:.2e}",
                max_difference(&gpu, &cpu)
            );
            assert!(distance <= HISTOGRAM_L1, "K={k_atoms} {norm:?}: L1 {distance}");
        }
    }
}

/// Descriptors on duplicated atoms (distance 0 to several) and at exact midpoints: ties go to
/// the lowest index on both sides.
#[test]
fn bof_ties_go_to_the_lowest_atom() {
    let Some(engine) = engine_or_skip() else { return };
    let dim = 25;
    let mut atoms: Vec<f32> = (0..20 * dim).map(|i| ((i * 7919) % 9) as f32 - 4.0).collect();
    let row3: Vec<f32> = atoms[3 * dim..4 * dim].to_vec();
    atoms[12 * dim..13 * dim].copy_from_slice(&row3);
    atoms[17 * dim..18 * dim].copy_from_slice(&row3);
    let codebook = Codebook::new(dim, atoms.clone(), vec![1; 20]).unwrap();
    let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
    let row = |j: usize| atoms[j * dim..(j + 1) * dim].to_vec();
    let mut frame = Vec::new();
    for j in [3, 12, 17, 0, 5, 19] {
        frame.extend(row(j));
    }
    for (a, b) in [(0, 1), (5, 2), (12, 4), (19, 18)] {
        frame.extend(row(a).iter().zip(row(b)).map(|(p, q)| (p + q) / 2.0));
    }
    let gpu = bof::histogram(&engine, &gpu_codebook, &frame).unwrap();
    let cpu = bof_histogram(&codebook, &frame).unwrap();
    println!("bof ties: gpu {gpu:?}");
    assert_eq!(gpu, cpu);
    // The copies 12 and 17 of atom 3 never win: their descriptors count as atom 3.
    assert!(gpu[3] >= 3, "{gpu:?}");
    assert_eq!(gpu[12] + gpu[17], 0);
}

#[test]
fn bof_empty_frame_and_bad_inputs() {
    let Some(engine) = engine_or_skip() else { return };
    let codebook = fitted_codebook(32, 25);
    let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
    for norm in [BofNorm::L1, BofNorm::L2] {
        assert_eq!(bof::encode(&engine, &gpu_codebook, &[], norm).unwrap(), vec![0.0; 32]);
    }
    assert_eq!(bof::histogram(&engine, &gpu_codebook, &[]).unwrap(), vec![0; 32]);
    let input_err = |r: Result<Vec<f32>, Error>| matches!(r, Err(Error::Input { .. }));
    assert!(input_err(bof::encode(&engine, &gpu_codebook, &[0.0; 24], BofNorm::L1)));
    assert!(input_err(bof::encode(&engine, &gpu_codebook, &[0.0; 208], BofNorm::L1)));
    let mut inf = vec![0.0; 50];
    inf[3] = f32::INFINITY;
    assert!(input_err(bof::encode(&engine, &gpu_codebook, &inf, BofNorm::L2)));
}

/// Frame-sized and dataset-sized inputs (2000 and 20000 descriptors, K = 256): the same
/// counts and histograms as the CPU. Speed is in `benches/gpu.rs`.
#[test]
fn bof_matches_cpu_on_large_inputs() {
    let Some(engine) = engine_or_skip() else { return };
    let codebook = fitted_codebook(256, 25);
    let gpu_codebook = llc::upload_codebook(&engine, &codebook).unwrap();
    for n in [2000, 20000] {
        let frame = blob_descriptors(n, 25, 11, 8);
        let gpu = bof::encode(&engine, &gpu_codebook, &frame, BofNorm::L1).unwrap();
        let cpu = bof_encode(&codebook, &frame, BofNorm::L1).unwrap();
        let distance = l1(&gpu, &cpu);
        assert!(distance <= HISTOGRAM_L1, "n={n}: L1 {distance}");
    }
}
