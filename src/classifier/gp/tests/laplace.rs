//! The Laplace approximation's matrices against dense formulas, and warm starts.

use faer::linalg::solvers::DenseSolveCore;
use faer::{Mat, MatRef, Side};
use kernels_ref::rng::SplitMix64;
use std::f64::consts::PI;

use crate::classifier::gp::factorisation::factorise;
use crate::classifier::gp::laplace::{find_mode, softmax_rows, times_k, WarmStart};
use crate::classifier::gp::posterior::{expected_softmax, Posterior};

/// A small RBF kernel matrix on random 2-D points and labels.
fn problem(n: usize, n_classes: usize, seed: u64) -> (Mat<f64>, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let points: Vec<[f64; 2]> =
        (0..n).map(|_| [rng.next_f64() * 3.0, rng.next_f64() * 3.0]).collect();
    let labels: Vec<usize> =
        (0..n).map(|i| if i < n_classes { i } else { rng.below(n_classes) }).collect();
    let k = Mat::from_fn(n, n, |i, j| {
        let d2 = (points[i][0] - points[j][0]).powi(2) + (points[i][1] - points[j][1]).powi(2);
        2.0 * (-d2 / 2.0).exp()
    });
    (k, labels)
}

/// The Cn x Cn block-diagonal matrix with `n_classes` copies of `k`.
fn dense_block_diagonal(k: MatRef<'_, f64>, n_classes: usize) -> Mat<f64> {
    let n = k.nrows();
    let big = n * n_classes;
    Mat::from_fn(big, big, |p, q| if p / n == q / n { k[(p % n, q % n)] } else { 0.0 })
}

/// W = D - Pi Pi^T (R&W eq. 3.38) as a dense Cn x Cn matrix, class-major.
fn dense_w(pi: MatRef<'_, f64>, n: usize, n_classes: usize) -> Mat<f64> {
    let big = n * n_classes;
    Mat::from_fn(big, big, |p, q| {
        let (c, i, d, j) = (p / n, p % n, q / n, q % n);
        if i != j {
            0.0
        } else {
            (if c == d { pi[(i, c)] } else { 0.0 }) - pi[(i, c)] * pi[(i, d)]
        }
    })
}

#[test]
fn log_determinant_matches_dense_computation() {
    let (n, n_classes) = (7, 3);
    let (k, _) = problem(n, n_classes, 1);
    let mut rng = SplitMix64::new(2);
    let f = Mat::from_fn(n, n_classes, |_, _| 2.0 * rng.next_f64() - 1.0);
    let pi = softmax_rows(f.as_ref());
    let fac = factorise(k.as_ref(), pi.as_ref()).unwrap();
    // |I + KW| = |K| |K⁻¹ + W| with the dense Cn x Cn block-diagonal K and W = D − ΠΠᵀ.
    let k_big = dense_block_diagonal(k.as_ref(), n_classes);
    let w = dense_w(pi.as_ref(), n, n_classes);
    let log_det = |m: &Mat<f64>| {
        let l = m.llt(Side::Lower).unwrap();
        2.0 * (0..m.nrows()).map(|i| l.L()[(i, i)].ln()).sum::<f64>()
    };
    let k_inv = k_big.llt(Side::Lower).unwrap().inverse();
    let dense = log_det(&k_big) + log_det(&(&k_inv + &w));
    assert!((2.0 * fac.half_log_det - dense).abs() < 1e-8, "{} vs {dense}", 2.0 * fac.half_log_det);
}

#[test]
fn warm_and_cold_starts_reach_the_same_mode() {
    let (k, labels) = problem(30, 3, 3);
    let cold = find_mode(k.as_ref(), &labels, 3, None).unwrap();
    let nudged = Mat::from_fn(30, 3, |i, c| cold.alpha[(i, c)] * 0.7);
    let nudged_latent = times_k(k.as_ref(), nudged.as_ref());
    let single = cold.factorisation.to_precision::<f32>();
    let start = WarmStart {
        alpha: nudged.as_ref(),
        latent: nudged_latent.as_ref(),
        kernel: cold.kernel_f32.as_ref(),
        factorisation: &single,
    };
    let warm = find_mode(k.as_ref(), &labels, 3, Some(start)).unwrap();
    assert!(warm.newton_iterations < cold.newton_iterations);
    assert!((warm.log_marginal_likelihood - cold.log_marginal_likelihood).abs() < 1e-9);
    for c in 0..3 {
        for i in 0..30 {
            assert!((warm.latent[(i, c)] - cold.latent[(i, c)]).abs() < 1e-7);
        }
    }
}

#[test]
fn predictive_covariance_matches_dense_formula() {
    let (n, n_classes) = (6, 3);
    let (k, labels) = problem(n + 1, n_classes, 4);
    // The last point is the test point.
    let k_train = Mat::from_fn(n, n, |i, j| k[(i, j)]);
    let k_star = Mat::from_fn(n, 1, |i, _| k[(i, n)]);
    let mode = find_mode(k_train.as_ref(), &labels[..n], n_classes, None).unwrap();
    let pi = softmax_rows(mode.latent.as_ref());
    let posterior = Posterior::new(mode.latent.as_ref(), &labels[..n], mode.factorisation);
    let (_, covs) = posterior.latent_moments(k_star.as_ref(), &[k[(n, n)]]);
    // cov(f*) = k** I − Q*ᵀ W (I + K W)⁻¹ Q* with everything dense.
    let big = n * n_classes;
    let k_big = dense_block_diagonal(k_train.as_ref(), n_classes);
    let w = dense_w(pi.as_ref(), n, n_classes);
    let i_plus_kw = Mat::from_fn(big, big, |p, q| if p == q { 1.0 } else { 0.0 }) + &k_big * &w;
    let inverse = i_plus_kw.partial_piv_lu().inverse();
    let middle = &w * &inverse;
    let q_star =
        Mat::from_fn(big, n_classes, |p, c| if p / n == c { k_star[(p % n, 0)] } else { 0.0 });
    let reduction = q_star.transpose() * &middle * &q_star;
    for c in 0..n_classes {
        for d in 0..n_classes {
            let dense = if c == d { k[(n, n)] } else { 0.0 } - reduction[(c, d)];
            assert!((covs[0][c * n_classes + d] - dense).abs() < 1e-9, "{c},{d}");
        }
    }
}

#[test]
fn expected_softmax_of_a_point_mass_is_the_softmax() {
    let mean = [0.5, -1.0, 2.0];
    let p = expected_softmax(&mean, &[0.0; 9], 10, 1);
    let exact = softmax_rows(Mat::from_fn(1, 3, |_, c| mean[c]).as_ref());
    for c in 0..3 {
        assert!((p[c] - exact[(0, c)]).abs() < 1e-15);
    }
    // A wide, symmetric spread pulls the probabilities towards each other.
    let wide = expected_softmax(&[1.0, 0.0], &[25.0, 0.0, 0.0, 25.0], 2000, 2);
    assert!(wide[0] > 0.5 && wide[0] < 0.6, "{wide:?}");
    assert!((wide.iter().sum::<f64>() - 1.0).abs() < 1e-12);
}

#[test]
fn log_marginal_likelihood_is_eq_3_44_computed_densely() {
    // log q(y | X, θ) = −½ f̂ᵀK⁻¹f̂ + yᵀf̂ − Σ_i log Σ_c exp f̂_i^c − ½ log|I + KW| (R&W eq.
    // 3.44 with |B| = |I + W^½ K W^½| = |I + KW|), from the mode's f̂ alone: K⁻¹f̂ by a dense
    // inverse (not the search's a), the determinant from the dense Cn x Cn matrices.
    let (n, n_classes) = (8, 3);
    let (k, labels) = problem(n, n_classes, 5);
    let mode = find_mode(k.as_ref(), &labels, n_classes, None).unwrap();
    let k_big = dense_block_diagonal(k.as_ref(), n_classes);
    let k_inv = k_big.llt(Side::Lower).unwrap().inverse();
    let f = Mat::from_fn(n * n_classes, 1, |p, _| mode.latent[(p % n, p / n)]);
    let quadratic = (f.transpose() * &k_inv * &f)[(0, 0)];
    let fit: f64 = (0..n)
        .map(|i| {
            let row: Vec<f64> = (0..n_classes).map(|c| mode.latent[(i, c)]).collect();
            row[labels[i]] - row.iter().map(|v| v.exp()).sum::<f64>().ln()
        })
        .sum();
    let pi = softmax_rows(mode.latent.as_ref());
    let w = dense_w(pi.as_ref(), n, n_classes);
    let log_det = |m: &Mat<f64>| {
        let l = m.llt(Side::Lower).unwrap();
        2.0 * (0..m.nrows()).map(|i| l.L()[(i, i)].ln()).sum::<f64>()
    };
    let log_det_b = log_det(&k_big) + log_det(&(&k_inv + &w));
    let dense = -0.5 * quadratic + fit - 0.5 * log_det_b;
    assert!(
        (mode.log_marginal_likelihood - dense).abs() < 1e-7,
        "{} vs {dense}",
        mode.log_marginal_likelihood
    );
    // And it is a maximum of Ψ along the latent directions: moving f̂ lowers −½ fᵀK⁻¹f + yᵀf
    // − Σ log Σ exp f.
    let psi_dense = |f: &Mat<f64>| {
        let q = (f.transpose() * &k_inv * f)[(0, 0)];
        let data: f64 = (0..n)
            .map(|i| {
                let row: Vec<f64> = (0..n_classes).map(|c| f[(c * n + i, 0)]).collect();
                row[labels[i]] - row.iter().map(|v| v.exp()).sum::<f64>().ln()
            })
            .sum();
        -0.5 * q + data
    };
    let at_mode = psi_dense(&f);
    for p in 0..n * n_classes {
        for step in [-1e-3, 1e-3] {
            let mut moved = f.clone();
            moved[(p, 0)] += step;
            assert!(psi_dense(&moved) < at_mode, "component {p}, step {step}");
        }
    }
}

#[test]
fn expected_softmax_of_two_classes_is_the_logistic_gaussian_integral() {
    // With two classes softmax(f)[0] = σ(f0 − f1), and f0 − f1 ~ N(μ0 − μ1, a + c − 2b), so
    // E[softmax[0]] = ∫ σ(t) N(t) dt: a 1-D integral, by the trapezoid rule on ±10 sd.
    let (mean, cov): ([f64; 2], [f64; 4]) = ([0.7, -0.4], [2.0, 0.5, 0.5, 1.5]);
    let (mu, var) = (mean[0] - mean[1], cov[0] + cov[3] - 2.0 * cov[1]);
    let sd = var.sqrt();
    let steps = 20_000;
    let h = 20.0 * sd / steps as f64;
    let integral: f64 = (0..=steps)
        .map(|s| {
            let t = mu - 10.0 * sd + s as f64 * h;
            let density = (-(t - mu).powi(2) / (2.0 * var)).exp() / (sd * (2.0 * PI).sqrt());
            let weight = if s == 0 || s == steps { 0.5 } else { 1.0 };
            weight * h * density / (1.0 + (-t).exp())
        })
        .sum();
    let p = expected_softmax(&mean, &cov, 50_000, 7);
    // 10^5 samples of a quantity in [0, 1]: the standard error is below 0.0016.
    assert!((p[0] - integral).abs() < 0.005, "{} vs {integral}", p[0]);
    assert!((p[1] - (1.0 - integral)).abs() < 0.005);
    // Not the plug-in softmax of the mean, which the spread pulls it away from.
    let plug_in = 1.0 / (1.0 + (-mu).exp());
    assert!((plug_in - integral).abs() > 0.03, "{plug_in} vs {integral}");
}
