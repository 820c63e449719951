//! The unaccelerated algorithm, as this module had it before the bounds: the reference the
//! accelerated code must match bit for bit.

use crate::encoding::kmeans::seeding::sample_by_potential;
use crate::encoding::kmeans::{
    nearest_atom, squared_distance, CheckedKMeansParams, Codebook, CHUNK_ROWS,
};

pub fn seed(params: &CheckedKMeansParams, data: &[f32], dim: usize) -> Option<Vec<f32>> {
    let n = data.len() / dim;
    let mut rng = kernels_ref::rng::SplitMix64::new(params.seed());
    let first = rng.below(n);
    let mut centres = data[first * dim..(first + 1) * dim].to_vec();
    let mut closest = vec![0f32; n];
    let mut chunk_potentials = update_closest(data, dim, &centres, &mut closest, true);
    for _ in 1..params.k() {
        let potential: f64 = chunk_potentials.iter().sum();
        if potential <= 0.0 {
            return None;
        }
        let candidates: Vec<usize> = (0..params.local_trials())
            .map(|_| sample_by_potential(&closest, &chunk_potentials, rng.next_f64() * potential))
            .collect();
        let best = if candidates.len() == 1 {
            candidates[0]
        } else {
            best_candidate(data, dim, &closest, &candidates)
        };
        let centre = &data[best * dim..(best + 1) * dim];
        chunk_potentials = update_closest(data, dim, centre, &mut closest, false);
        centres.extend_from_slice(centre);
    }
    Some(centres)
}

fn update_closest(
    data: &[f32],
    dim: usize,
    centre: &[f32],
    closest: &mut [f32],
    reset: bool,
) -> Vec<f64> {
    data.chunks(CHUNK_ROWS * dim)
        .zip(closest.chunks_mut(CHUNK_ROWS))
        .map(|(rows, closest)| {
            let mut sum = 0f64;
            for (row, c) in rows.chunks_exact(dim).zip(closest) {
                let d = squared_distance(row, centre);
                if reset || d < *c {
                    *c = d;
                }
                sum += *c as f64;
            }
            sum
        })
        .collect()
}

fn best_candidate(data: &[f32], dim: usize, closest: &[f32], candidates: &[usize]) -> usize {
    let per_chunk: Vec<Vec<f64>> = data
        .chunks(CHUNK_ROWS * dim)
        .zip(closest.chunks(CHUNK_ROWS))
        .map(|(rows, closest)| {
            (candidates.iter())
                .map(|&c| {
                    let centre = &data[c * dim..(c + 1) * dim];
                    (rows.chunks_exact(dim).zip(closest))
                        .map(|(row, &d)| squared_distance(row, centre).min(d) as f64)
                        .sum::<f64>()
                })
                .collect()
        })
        .collect();
    let mut best = (candidates[0], f64::INFINITY);
    for (t, &candidate) in candidates.iter().enumerate() {
        let potential: f64 = per_chunk.iter().map(|chunk| chunk[t]).sum();
        if potential < best.1 {
            best = (candidate, potential);
        }
    }
    best.0
}

/// The plain assignment step, with the changed count and the inertia.
pub fn assign(
    data: &[f32],
    dim: usize,
    centres: &[f32],
    labels: &mut [usize],
    distances: &mut [f32],
) -> (usize, f64) {
    let per_chunk: Vec<(usize, f64)> = data
        .chunks(CHUNK_ROWS * dim)
        .zip(labels.chunks_mut(CHUNK_ROWS))
        .zip(distances.chunks_mut(CHUNK_ROWS))
        .map(|((rows, labels), distances)| {
            let (mut changed, mut inertia) = (0, 0f64);
            let rows = rows.chunks_exact(dim).zip(labels).zip(distances);
            for ((row, label), distance) in rows {
                let (j, d) = nearest_atom(centres, dim, row);
                changed += usize::from(j != *label);
                *label = j;
                *distance = d;
                inertia += d as f64;
            }
            (changed, inertia)
        })
        .collect();
    per_chunk.iter().fold((0, 0.0), |(c, s), &(dc, ds)| (c + dc, s + ds))
}

pub fn update_centres(
    data: &[f32],
    dim: usize,
    k: usize,
    labels: &mut [usize],
    distances: &[f32],
) -> Vec<f32> {
    let mut sums = vec![0f64; k * dim];
    let mut counts = vec![0u64; k];
    for (row, &label) in data.chunks_exact(dim).zip(labels.iter()) {
        counts[label] += 1;
        for (s, &v) in sums[label * dim..(label + 1) * dim].iter_mut().zip(row) {
            *s += v as f64;
        }
    }
    if counts.contains(&0) {
        let mut farthest_first: Vec<usize> = (0..labels.len()).collect();
        farthest_first.sort_by(|&a, &b| distances[b].total_cmp(&distances[a]).then(a.cmp(&b)));
        let mut donors = farthest_first.into_iter();
        for empty in 0..k {
            if counts[empty] != 0 {
                continue;
            }
            let Some(row_index) = donors.by_ref().find(|&i| counts[labels[i]] > 1) else {
                break;
            };
            let row = &data[row_index * dim..(row_index + 1) * dim];
            let old = labels[row_index];
            counts[old] -= 1;
            for (s, &v) in sums[old * dim..(old + 1) * dim].iter_mut().zip(row) {
                *s -= v as f64;
            }
            counts[empty] = 1;
            for (s, &v) in sums[empty * dim..(empty + 1) * dim].iter_mut().zip(row) {
                *s = v as f64;
            }
            labels[row_index] = empty;
        }
    }
    sums.chunks_exact(dim)
        .zip(&counts)
        .flat_map(|(sum, &count)| sum.iter().map(move |&s| (s / count.max(1) as f64) as f32))
        .collect()
}

pub fn fit(params: &CheckedKMeansParams, data: &[f32], dim: usize) -> Option<Codebook> {
    let (n, k) = (data.len() / dim, params.k());
    let mut centres = seed(params, data, dim)?;
    let (mut labels, mut distances) = (vec![0usize; n], vec![0f32; n]);
    let (_, mut inertia) = assign(data, dim, &centres, &mut labels, &mut distances);
    let mut iterations = 0;
    while iterations < params.max_iter() {
        iterations += 1;
        centres = update_centres(data, dim, k, &mut labels, &distances);
        let previous_inertia = inertia;
        let changed;
        (changed, inertia) = assign(data, dim, &centres, &mut labels, &mut distances);
        if changed == 0 || previous_inertia - inertia <= params.tol() * previous_inertia {
            break;
        }
    }
    let mut populations = vec![0u64; k];
    for &label in &labels {
        populations[label] += 1;
    }
    // Built directly: very large data can leave non-finite atoms, which
    // `Codebook::new` refuses.
    Some(Codebook { dim, atoms: centres, populations, inertia, iterations })
}
