//! Results recorded by the implementation before the reused factorisations: the search, the
//! fitted hyperparameters, `log q` and the predictions, and saved models that still load.

use kernels_ref::rng::SplitMix64;

use crate::classifier::gp::{
    fit_with_tolerances, laplace_mode, starting_hyperparameters, GpClassifier, GpKernel, GpParams,
    KernelHyperparameters, VALUE_TOLERANCE,
};
use crate::classifier::{Classifier, Samples};

/// 4 overlapping classes in 30 dimensions: centres uniform in [0, 1]^30 (seed 7), each row
/// its class centre plus uniform noise of half-width 1.5, the labels cycling through the
/// classes.
fn reference_problem(rows: usize, seed: u64) -> (Samples, Vec<usize>) {
    let (d, n_classes) = (30, 4);
    let mut rng = SplitMix64::new(7);
    let centres: Vec<Vec<f64>> =
        (0..n_classes).map(|_| (0..d).map(|_| rng.next_f64()).collect()).collect();
    let mut rng = SplitMix64::new(seed);
    let mut data = Vec::with_capacity(rows * d);
    let mut labels = Vec::with_capacity(rows);
    for i in 0..rows {
        let c = i % n_classes;
        for centre in &centres[c] {
            data.push(centre + 1.5 * (2.0 * rng.next_f64() - 1.0));
        }
        labels.push(c);
    }
    (Samples::new(rows, d, data), labels)
}

fn relative_error(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
}

/// What the implementation with one exact factorisation per Newton step (no reused
/// factorisations, no warm start from the previous mode's f) gave on
/// `reference_problem(100, 1)` (100 x 30, 4 classes), with default settings but 15
/// evaluations and the Nelder-Mead tolerances of then, predicting
/// `reference_problem(5, 2)`. Mode searches now take other steps to the same mode, which
/// both determine only to within the gradient tolerance (1e-9 on `a`, so up to about
/// 1e-6 on `f̂ = K a` with this problem's σ_f). Allowed: log q at fixed hyperparameters
/// within 1e-9 relative (found 3e-13), the optimised hyperparameters (15 Nelder-Mead
/// evaluations that must take the same path) within 1e-5 relative (found 2e-9), log q
/// there within 1e-8 relative (found 2e-9) and the predicted probabilities (seeded Monte
/// Carlo) within 1e-4 (found 6e-7). (On a 200-row version of the problem and all 40
/// evaluations: 4e-12, equal, 2e-10 and 1e-6.)
#[test]
fn reproduces_results_recorded_before_the_reused_factorisations() {
    struct Recorded {
        kernel: GpKernel,
        start_log_q: f64,
        fitted: [f64; 2],
        fitted_log_q: f64,
        probabilities: [[f64; 4]; 5],
    }
    let recorded = [
        Recorded {
            kernel: GpKernel::Rbf,
            start_log_q: -125.46660835825018,
            fitted: [10.810412509578727, 7.161718742493711],
            fitted_log_q: -107.77974818828328,
            probabilities: [
                [0.7750826408088562, 0.07679049461723679, 0.06249382657417124, 0.08563303799973503],
                [0.02994071410205931, 0.4878217031753811, 0.14284022827591583, 0.3393973544466436],
                [0.3677794304974802, 0.051002520788054624, 0.5159264323005945, 0.06529161641387075],
                [0.19333587901120183, 0.07216893262151776, 0.0566592494933784, 0.6778359388739027],
                [0.5868755103324453, 0.11137908945611229, 0.11283747161463846, 0.18890792859680317],
            ],
        },
        Recorded {
            kernel: GpKernel::Linear,
            start_log_q: -115.70521951865288,
            fitted: [0.5043415191522255, 1.8107660721193872],
            fitted_log_q: -104.26889164851767,
            probabilities: [
                [0.8084075553731989, 0.05772573350211875, 0.0507522790893602, 0.08311443203532265],
                [0.020870008321831713, 0.474812250445465, 0.11876272104110785, 0.38555502019159565],
                [
                    0.36706788888228814,
                    0.028880635292962788,
                    0.5516740597279272,
                    0.05237741609682213,
                ],
                [0.1902348448876509, 0.07479385275765647, 0.04484731906828731, 0.6901239832864053],
                [0.6281056297553695, 0.09557344293659586, 0.09367377839340435, 0.1826471489146313],
            ],
        },
    ];
    let (x, y) = reference_problem(100, 1);
    let (x_test, _) = reference_problem(5, 2);
    for r in recorded {
        let start = starting_hyperparameters(r.kernel, &x);
        let mode = laplace_mode(&x, &y, 4, &start).unwrap();
        let e = relative_error(mode.log_marginal_likelihood, r.start_log_q);
        assert!(e < 1e-9, "{:?}: log q at the start differs by {e:e}", r.kernel);
        let params = GpParams::new().kernel(r.kernel).max_evaluations(15).check().unwrap();
        let gp = fit_with_tolerances(&params, &x, &y, 4, 1e-3, 1e-2).unwrap();
        assert_eq!(gp.evaluations(), 15);
        let fitted = match gp.hyperparameters() {
            KernelHyperparameters::Rbf { length_scale, signal_std } => [length_scale, signal_std],
            KernelHyperparameters::Linear { signal_std, bias_std } => [signal_std, bias_std],
        };
        for (got, want) in fitted.iter().zip(r.fitted) {
            let e = relative_error(*got, want);
            assert!(e < 1e-5, "{:?}: hyperparameters {fitted:?} vs {:?}", r.kernel, r.fitted);
        }
        let e = relative_error(gp.log_marginal_likelihood(), r.fitted_log_q);
        assert!(e < 1e-8, "{:?}: fitted log q differs by {e:e}", r.kernel);
        for (i, want) in r.probabilities.iter().enumerate() {
            let got = gp.scores(x_test.row(i));
            let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst < 1e-4, "{:?} row {i}: {got:?} vs {want:?}", r.kernel);
        }
    }
}

/// With the default tolerances the search on the problem above stops before the
/// tolerances of then did (after 40 and 34 evaluations), within [`VALUE_TOLERANCE`] of
/// the `log q` it reached then.
#[test]
fn default_search_converges_early_without_losing_likelihood() {
    let (x, y) = reference_problem(100, 1);
    let then =
        [(GpKernel::Rbf, 40, -107.57926157859492), (GpKernel::Linear, 34, -104.25013213168688)];
    for (kernel, evaluations, log_q) in then {
        let gp = GpParams::new().kernel(kernel).check().unwrap().fit(&x, &y, 4).unwrap();
        assert!(gp.evaluations() < evaluations, "{kernel:?}: {} evaluations", gp.evaluations());
        let loss = log_q - gp.log_marginal_likelihood();
        assert!(loss < VALUE_TOLERANCE, "{kernel:?}: log q {loss} below the old search's");
    }
}

/// Models serialised by the implementation before the reused factorisations load and
/// predict what they predicted then (to rounding).
#[test]
fn loads_models_saved_before_the_reused_factorisations() {
    let saved = [
        (
            concat!(
                r#"{"hyperparameters":{"Rbf":{"length_scale":1.072543662286626,"#,
                r#""signal_std":7.38905609893065}},"n_classes":3,"x_train":{"rows":12,"#,
                r#""cols":2,"data":[0.0,0.1,0.4,-0.2,-0.3,0.3,0.2,0.5,3.0,0.2,3.4,-0.1,"#,
                r#"2.7,0.6,3.1,0.9,0.2,3.1,-0.4,2.8,0.5,3.3,0.1,2.5]},"labels":[0,0,0,0,"#,
                r#"1,1,1,1,2,2,2,2],"latent_mode":[3.373341191185058,3.0754985540349082,"#,
                r#"3.1470153669087972,3.098324334180494,-1.6436740498098832,"#,
                r#"-1.5142878037933372,-1.4898578970064913,-1.5609339282195172,"#,
                r#"-1.7032614922545197,-1.4948089365377473,-1.5646180257127948,"#,
                r#"-1.368777764420878,-1.697708839909962,-1.4460200223387443,"#,
                r#"-1.6568491388395148,-1.6559037357257593,3.3546784971174417,"#,
                r#"3.01948112145828,3.143217981227695,3.1141246105397964,"#,
                r#"-1.683383083191628,-1.5917511745508677,-1.511238512419668,"#,
                r#"-1.7103344409288421,-1.6756323512751496,-1.6294785316962137,"#,
                r#"-1.490166228069334,-1.442420598454787,-1.7110044473076018,"#,
                r#"-1.5051933176649812,-1.6533600842212421,-1.5531906823203123,"#,
                r#"3.386644575446176,3.086560111088635,3.075856538132491,"#,
                r#"3.0791122053497375],"log_marginal_likelihood":-6.1404519802461355,"#,
                r#""evaluations":8,"predictive_samples":200,"seed":5}"#,
            ),
            [
                [0.37930170791675755, 0.30996774685222034, 0.3107305452310224],
                [0.3994602427200779, 0.22661142433268172, 0.3739283329472402],
                [0.30170409811757304, 0.3207260818444532, 0.37756982003797407],
            ],
        ),
        (
            concat!(
                r#"{"hyperparameters":{"Linear":{"signal_std":2.310948749283662,"#,
                r#""bias_std":2.398875293967098}},"n_classes":3,"x_train":{"rows":12,"#,
                r#""cols":2,"data":[0.0,0.1,0.4,-0.2,-0.3,0.3,0.2,0.5,3.0,0.2,3.4,-0.1,"#,
                r#"2.7,0.6,3.1,0.9,0.2,3.1,-0.4,2.8,0.5,3.3,0.1,2.5]},"labels":[0,0,0,0,"#,
                r#"1,1,1,1,2,2,2,2],"latent_mode":[1.9388163653353654,1.8963530004923288,"#,
                r#"1.9956028727767023,1.3689270391145378,-0.7239233490390008,"#,
                r#"-0.7663867138820355,-0.8666487120701406,-1.5076476883306045,"#,
                r#"-1.224727277027652,-0.4128627154913127,-1.6805375254139416,"#,
                r#"-0.5407588729722846,-1.0297682591948953,-0.3571286673195646,"#,
                r#"-1.5245441330387979,-0.9069325046343267,3.102869593986125,"#,
                r#"3.7755091858614556,2.5304631596414606,2.9702110700145035,"#,
                r#"-1.916129791144238,-2.6339745770793748,-1.57661503830186,"#,
                r#"-1.8222865474229974,-0.9090481061404585,-1.5392243331727318,"#,
                r#"-0.4710587397379083,-0.4619945344801904,-2.37894624494696,"#,
                r#"-3.0091224719792335,-1.663814447571173,-1.4625633816837316,"#,
                r#"3.1408570681719046,3.0468372925706717,3.257152563715832,"#,
                r#"2.363045420395295],"log_marginal_likelihood":-6.488205442029999,"#,
                r#""evaluations":8,"predictive_samples":200,"seed":5}"#,
            ),
            [
                [0.35321683579724467, 0.46174305514293906, 0.1850401090598162],
                [0.3565105660514519, 0.18420246870462786, 0.4592869652439203],
                [0.13836689660657542, 0.4395005443314578, 0.4221325590619669],
            ],
        ),
    ];
    for (json, expected) in saved {
        let gp: GpClassifier = serde_json::from_str(json).unwrap();
        for (probe, want) in [[1.5, 0.2], [0.3, 1.4], [2.0, 2.0]].iter().zip(expected) {
            let got = gp.scores(probe);
            let worst = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst < 1e-9, "{probe:?}: {got:?} vs {want:?}");
            assert_eq!(gp.predict(probe), crate::classifier::argmax(&want));
        }
    }
}
