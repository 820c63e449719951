//! Tests of the line chart (the font and canvas test themselves).

use super::*;

fn chart(series: Vec<Series>) -> LineChart {
    LineChart {
        title: "Accuracy against codebook size".into(),
        x_label: "codebook size K".into(),
        y_label: "accuracy (%)".into(),
        x_log2: true,
        series,
        width: 800,
        height: 500,
    }
}

fn series(name: &str, points: &[(f64, f64, f64)]) -> Series {
    Series { name: name.into(), points: points.to_vec() }
}

/// The codebook-size curve the experiments plot.
fn codebook_curve() -> LineChart {
    let ks = [32.0, 64.0, 128.0, 256.0, 512.0];
    let curve = |acc: [f64; 5], sd: [f64; 5]| -> Vec<(f64, f64, f64)> {
        (0..5).map(|i| (ks[i], acc[i], sd[i])).collect()
    };
    chart(vec![
        Series {
            name: "BSP+BoF".into(),
            points: curve([38.2, 42.5, 46.1, 48.0, 47.3], [2.1, 1.8, 2.4, 1.9, 2.2]),
        },
        Series {
            name: "BSP+LLC".into(),
            points: curve([41.0, 45.2, 49.8, 52.3, 53.1], [1.9, 2.0, 1.7, 2.1, 1.8]),
        },
        Series {
            name: "FINDDD+BoF".into(),
            points: curve([34.5, 37.9, 40.2, 43.6, 44.8], [2.5, 2.2, 2.6, 2.0, 2.3]),
        },
    ])
}

fn pixel(c: &Canvas, (x, y): (f64, f64)) -> [u8; 3] {
    c.get(x.round() as usize, y.round() as usize).unwrap()
}

#[test]
fn data_points_have_their_series_colour() {
    let chart = codebook_curve();
    let (c, d) = render(&chart).unwrap();
    for (i, s) in chart.series.iter().enumerate() {
        for &(x, y, _) in &s.points {
            assert_eq!(pixel(&c, (d.x.px(x), d.y.px(y))), series_colour(i), "{} at K={x}", s.name);
        }
    }
    assert_ne!(series_colour(0), series_colour(1));
    assert_ne!(series_colour(1), series_colour(2));
    let (w, h, rgb) = line_chart_rgb(&chart).unwrap();
    assert_eq!((w, h), (800, 500));
    assert_eq!(rgb, c.rgb);
}

#[test]
fn log2_axis_spaces_doublings_evenly_and_y_ticks_are_round() {
    let (_, d) = render(&codebook_curve()).unwrap();
    let gaps: Vec<f64> =
        [32.0, 64.0, 128.0, 256.0, 512.0].windows(2).map(|k| d.x.px(k[1]) - d.x.px(k[0])).collect();
    assert!(gaps.iter().all(|g| (g - gaps[0]).abs() < 1e-9 && *g > 50.0), "{gaps:?}");
    // Data incl. error bars span 32.0..54.9: padded and rounded out to 30..60 %.
    assert_eq!((d.y.lo, d.y.hi), (30.0, 60.0));
    assert_eq!(nice_ticks(30.7, 59.3, 10), (30.0, 5.0, 7));
    assert_eq!(nice_ticks(30.7, 59.3, 4), (30.0, 10.0, 4));
    assert_eq!(nice_ticks(-4.74, 2.74, 10), (-5.0, 1.0, 9));
    assert_eq!(nice_ticks(0.02, 0.97, 6), (0.0, 0.2, 6));
    assert_eq!(tick_label(35.0, 5.0), "35");
    assert_eq!(tick_label(0.75, 0.25), "0.75");
    assert_eq!(tick_label(-1e-17, 0.5), "0.0");
    assert_eq!(sig_label(512.0, 4), "512");
    assert_eq!(sig_label(0.125, 4), "0.125");
    assert_eq!(sig_label(1.5e9, 4), "1.5e9");
}

#[test]
fn error_bars_span_plus_minus_one_std() {
    let with = chart(vec![series("a", &[(64.0, 50.0, 10.0)])]);
    let without = chart(vec![series("a", &[(64.0, 50.0, 0.0)])]);
    let (c, d) = render(&with).unwrap();
    let (c0, d0) = render(&without).unwrap();
    let ink = series_colour(0);
    for v in [41.0, 45.0, 55.0, 59.0, 60.0, 40.0] {
        assert_eq!(pixel(&c, (d.x.px(64.0), d.y.px(v))), ink, "bar at {v}");
    }
    // Caps at the ends, off the bar's axis.
    assert_eq!(pixel(&c, (d.x.px(64.0) + 4.0, d.y.px(60.0))), ink);
    assert_eq!(pixel(&c, (d.x.px(64.0) - 4.0, d.y.px(40.0))), ink);
    assert_ne!(pixel(&c, (d.x.px(64.0), d.y.px(63.0))), ink, "bar longer than 1 std");
    assert_ne!(pixel(&c0, (d0.x.px(64.0), d0.y.px(50.0) - 20.0)), ink, "bar drawn for std 0");
}

#[test]
fn legend_names_every_series_away_from_the_data() {
    let chart = codebook_curve();
    let (c, d) = render(&chart).unwrap();
    let (x0, y0, x1, y1) = d.legend;
    assert!(x1 - x0 > text_width("FINDDD+BoF", 2) as i64 && y1 - y0 > 3 * text_height(2) as i64);
    let inside = |ink: [u8; 3]| {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| c.get(x as usize, y as usize) == Some(ink))
            .count()
    };
    for i in 0..3 {
        assert!(inside(series_colour(i)) > 20, "series {i} missing from the legend");
    }
    assert!(inside(TEXT) > 3 * 40, "legend text missing");
    // It went to the corner with the least data in it: no data point lies under it.
    for s in &chart.series {
        for &(x, y, _) in &s.points {
            let (px, py) = (d.x.px(x) as i64, d.y.px(y) as i64);
            assert!(
                !(x0 - 8..x1 + 8).contains(&px) || !(y0 - 8..y1 + 8).contains(&py),
                "legend covers {x}, {y}"
            );
        }
    }
}

#[test]
fn invalid_charts_are_parameter_errors() {
    let ok = codebook_curve();
    let mut cases: Vec<(LineChart, &str)> = Vec::new();
    let mut with = |what: &'static str, edit: &dyn Fn(&mut LineChart)| {
        let mut c = ok.clone();
        edit(&mut c);
        cases.push((c, what));
    };
    with("no series", &|c| c.series.clear());
    with("has no points", &|c| c.series[1].points.clear());
    with("not finite", &|c| c.series[0].points[2].1 = f64::NAN);
    with("not finite", &|c| c.series[0].points[2].0 = f64::INFINITY);
    with("not finite", &|c| c.series[2].points[0].2 = f64::NEG_INFINITY);
    with("negative standard deviation", &|c| c.series[0].points[0].2 = -1.0);
    with("x <= 0", &|c| c.series[0].points[0].0 = 0.0);
    with("x <= 0", &|c| c.series[2].points[4].0 = -64.0);
    with("width 199", &|c| c.width = 199);
    with("height 8001", &|c| c.height = 8001);
    with("width 0", &|c| c.width = 0);
    with("too wide a range", &|c| {
        (c.series[0].points[0].1, c.series[0].points[1].1) = (-1e308, 1e308)
    });
    for (chart, what) in cases {
        let Err(e) = line_chart_rgb(&chart) else { panic!("{what}: no error") };
        assert!(matches!(e, Error::Parameter { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains(what) && msg.contains("line chart") && !msg.contains('\n'), "{msg}");
        let dir = tempfile::tempdir().unwrap();
        assert!(write_line_chart(&chart, &dir.path().join("c.png")).is_err());
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            0,
            "a file was written for {what}"
        );
    }
    // x <= 0 is fine on a linear axis.
    let mut linear = ok.clone();
    linear.x_log2 = false;
    linear.series[0].points[0].0 = -5.0;
    assert!(line_chart_rgb(&linear).is_ok());
}

#[test]
fn odd_but_valid_charts_render() {
    let p = |pts: &[(f64, f64, f64)]| vec![series("s", pts)];
    let mut charts = vec![
        chart(p(&[(1.0, 0.0, 0.0)])),
        chart(p(&[(5.0, 3.0, 0.0), (5.0, 3.0, 0.0)])),
        chart(p(&[(1e-300, 1e300, 1e300), (1e300, -1e300, 0.0)])),
        chart(p(&[(1.0, 1e-310, 0.0), (2.0, 5e-324, 0.0)])),
        chart(p(&[(0.001, 1.0, 0.0), (0.002, 1.0 + 1e-15, 0.0)])),
        chart(
            (0..13)
                .map(|i| {
                    series(
                        &format!("série {i} with a long name ~{{}}|"),
                        &[(i as f64 + 1.0, i as f64, 1.0)],
                    )
                })
                .collect(),
        ),
        chart(p(&[(3.0, 1e12, 5e11), (9.0, 2e12, 0.0)])),
        LineChart {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            ..chart(p(&[(2.0, -4.0, 1.0), (8.0, -1.0, 0.5)]))
        },
        LineChart {
            title: "x".repeat(500),
            y_label: "y".repeat(500),
            ..chart(p(&[(2.0, 1.0, 0.0), (4.0, 2.0, 0.0)]))
        },
    ];
    charts.push(LineChart { width: 200, height: 200, ..codebook_curve() });
    charts.push(LineChart { width: 8000, height: 200, ..codebook_curve() });
    charts.push(LineChart { width: 200, height: 1200, x_log2: false, ..codebook_curve() });
    for (i, c) in charts.iter().enumerate() {
        let (w, h, rgb) = line_chart_rgb(c).unwrap_or_else(|e| panic!("chart {i}: {e}"));
        assert_eq!((w, h, rgb.len()), (c.width, c.height, c.width * c.height * 3));
        assert!(rgb.chunks(3).any(|px| px == series_colour(0)), "chart {i} shows no data");
    }
}

#[test]
fn png_file_holds_the_rendered_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("curve.png");
    std::fs::write(&path, b"old").unwrap();
    let chart = codebook_curve();
    write_line_chart(&chart, &path).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (800, 500));
    assert_eq!(img.into_raw(), line_chart_rgb(&chart).unwrap().2);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "temporary file left behind");
    let missing = dir.path().join("no/such/dir/c.png");
    assert!(matches!(write_line_chart(&chart, &missing), Err(Error::Io { .. })));
}
