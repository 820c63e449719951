use super::fold_tests::permissive;
use super::*;
use crate::rng::SplitMix64;

/// Constant maps of a fold bending across `dir` (curvature -0.1/mm), heights: 10 on the
/// ridge pixels, 0 elsewhere.
fn hand_scene(w: usize, h: usize, dir: [f64; 2]) -> SurfaceMaps {
    let k = -0.1;
    let c = |v: f64| Grid::new(w, h, v as f32);
    SurfaceMaps {
        z: c(0.0),
        zx: c(0.0),
        zy: c(0.0),
        zxx: c(k * dir[0] * dir[0]),
        zxy: c(k * dir[0] * dir[1]),
        zyy: c(k * dir[1] * dir[1]),
    }
}

/// The 8-connected one-pixel Bresenham line from `a` to `b`, clipped to the mask.
fn draw_line(m: &mut Mask, a: [i64; 2], b: [i64; 2]) {
    let (dx, dy) = ((b[0] - a[0]).abs(), -(b[1] - a[1]).abs());
    let (sx, sy) = ((b[0] - a[0]).signum(), (b[1] - a[1]).signum());
    let (mut x, mut y, mut err) = (a[0], a[1], dx + dy);
    loop {
        if x >= 0 && y >= 0 && (x as usize) < m.width() && (y as usize) < m.height() {
            m[(x as usize, y as usize)] = true;
        }
        if x == b[0] && y == b[1] {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

#[test]
fn the_walk_cannot_jump_a_one_pixel_line_at_any_angle() {
    let n = 41;
    let start = [20usize, 20];
    let mut ridges = Mask::new(n, n, false);
    ridges[(start[0], start[1])] = true;
    let mut height = Grid::new(n, n, 0.0f32);
    height[(start[0], start[1])] = 10.0;
    let p = permissive();
    let mut cases = 0;
    for walk_step in 0..48 {
        let walk = (walk_step as f64 * 3.75).to_radians();
        let dir = [walk.cos(), walk.sin()];
        let surface = hand_scene(n, n, dir);
        for line_step in 0..24 {
            let line = (line_step as f64 * 7.5 + 1.0).to_radians();
            if (line - walk).sin().abs() < 0.3 {
                continue; // nearly parallel: the walk would reach the line beyond 6 px
            }
            // One line 6 px ahead of the start and one 6 px behind, each 8-connected.
            let mut contours = Mask::new(n, n, false);
            let mut lines = [Mask::new(n, n, false), Mask::new(n, n, false)];
            for (side, m) in [1.0, -1.0].into_iter().zip(&mut lines) {
                let c = [20.5 + side * 6.0 * dir[0], 20.5 + side * 6.0 * dir[1]];
                let end = |t: f64| {
                    [(c[0] + t * line.cos()).floor() as i64, (c[1] + t * line.sin()).floor() as i64]
                };
                draw_line(m, end(-40.0), end(40.0));
                for (o, &v) in contours.data_mut().iter_mut().zip(m.data()) {
                    *o |= v;
                }
            }
            let region = Mask::new(n, n, true);
            let c =
                grasp_candidates(&surface, &height, &ridges, &contours, &region, 1.0, &p).unwrap();
            assert_eq!(c.len(), 1, "walk {walk_step}, line {line_step}");
            let g = &c[0];
            // contours[0] is along the canonical (dx > 0) sense of the direction.
            let ahead = if g.direction[0] * dir[0] + g.direction[1] * dir[1] > 0.0 { 0 } else { 1 };
            let hit = |q: [usize; 2], m: &Mask| m[(q[0], q[1])];
            assert!(hit(g.contours[ahead], &lines[0]), "walk {walk_step}, line {line_step}: {g:?}");
            assert!(hit(g.contours[1 - ahead], &lines[1]), "walk {walk_step}, line {line_step}");
            cases += 1;
        }
    }
    assert!(cases > 600, "{cases}");
}

#[test]
fn the_walk_does_not_slip_between_diagonal_pixels() {
    // Walking along (1, 1) from (10, 10): an 8-connected walk would step (13, 13) -> (14, 14)
    // between the line pixels (14, 13) and (13, 14) of x + y = 27.
    let n = 30;
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let surface = hand_scene(n, n, [h, h]);
    let mut contours = Mask::from_fn(n, n, |x, y| x + y == 27 || x + y == 7);
    let ridges = Mask::from_fn(n, n, |x, y| (x, y) == (10, 10));
    let height = Grid::from_fn(n, n, |x, y| if (x, y) == (10, 10) { 10.0f32 } else { 0.0 });
    let region = Mask::new(n, n, true);
    let p = permissive();
    let c = grasp_candidates(&surface, &height, &ridges, &contours, &region, 1.0, &p).unwrap();
    assert_eq!(c.len(), 1);
    // Through each pixel corner the walk steps in x first: (13, 13) -> (14, 13).
    assert_eq!(c[0].contours, [[14, 13], [3, 4]]);
    // Without the lines there is nothing to find within the search distance.
    contours.data_mut().fill(false);
    assert!(grasp_candidates(&surface, &height, &ridges, &contours, &region, 1.0, &p)
        .unwrap()
        .is_empty());
}

/// The doc-example scene: a fold along y at x = 10, contours at x = 4 and 16.
fn column_scene() -> (SurfaceMaps, Grid<f32>, Mask, Mask, Mask) {
    let (w, h) = (21, 5);
    let surface = hand_scene(w, h, [1.0, 0.0]);
    let height = Grid::from_fn(w, h, |x, _| if x == 10 { 12.0f32 } else { 2.0 });
    let ridges = Mask::from_fn(w, h, |x, y| x == 10 && y == 2);
    let contours = Mask::from_fn(w, h, |x, _| x == 4 || x == 16);
    (surface, height, ridges, contours, Mask::new(w, h, true))
}

#[test]
fn walks_stop_at_the_region_nan_other_ridges_and_the_search_limit() {
    let (s, height, ridges, contours, region) = column_scene();
    let p = GraspParams::default();
    let run = |h: &Grid<f32>, r: &Mask, reg: &Mask, p: &GraspParams| {
        grasp_candidates(&s, h, r, &contours, reg, 1.5, p).unwrap().len()
    };
    assert_eq!(run(&height, &ridges, &region, &p), 1);
    let mut cut = region.clone();
    cut[(13, 2)] = false;
    assert_eq!(run(&height, &ridges, &cut, &p), 0);
    let mut holed = height.clone();
    holed[(7, 2)] = f32::NAN;
    assert_eq!(run(&holed, &ridges, &region, &p), 0);
    let mut on_contour = height.clone();
    on_contour[(16, 2)] = f32::NAN;
    assert_eq!(run(&on_contour, &ridges, &region, &p), 0);
    let mut crest = ridges.clone();
    crest[(11, 2)] = true; // within OWN_CREST_PX: the start's own crest
    crest[(11, 1)] = true;
    // (11, 2) and (11, 1) are too low to be candidates of their own.
    assert_eq!(run(&height, &crest, &region, &p), 1);
    let mut other = ridges.clone();
    other[(14, 2)] = true; // another crest between the ridge and its contour
    assert_eq!(run(&height, &other, &region, &p), 0);
    // The contours are 6 px away along the walk, entered at 5.5 px.
    assert_eq!(run(&height, &ridges, &region, &GraspParams { max_search_px: 5.4, ..p.clone() }), 0);
    assert_eq!(run(&height, &ridges, &region, &GraspParams { max_search_px: 5.5, ..p.clone() }), 1);
    // Width 18 mm and height 10 mm against the limits.
    let width_limited = GraspParams { max_width_mm: 17.9, ..p.clone() };
    assert_eq!(run(&height, &ridges, &region, &width_limited), 0);
    let height_limited = GraspParams { min_height_mm: 10.5, max_height_mm: 20.0, ..p.clone() };
    assert_eq!(run(&height, &ridges, &region, &height_limited), 0);
    // A ridge pixel outside the region gives nothing; NaN derivatives give nothing.
    let mut outside = region.clone();
    outside[(10, 2)] = false;
    assert_eq!(run(&height, &ridges, &outside, &p), 0);
    let mut s2 = hand_scene(21, 5, [1.0, 0.0]);
    s2.zxy[(10, 2)] = f32::NAN;
    let c = grasp_candidates(&s2, &height, &ridges, &contours, &region, 1.5, &p).unwrap();
    assert!(c.is_empty());
}

#[test]
fn ties_are_broken_by_raster_order() {
    let (s, height, _, contours, region) = column_scene();
    let ridges = Mask::from_fn(21, 5, |x, _| x == 10);
    let c =
        grasp_candidates(&s, &height, &ridges, &contours, &region, 1.5, &GraspParams::default())
            .unwrap();
    let rows: Vec<usize> = c.iter().map(|g| g.ridge[1]).collect();
    assert_eq!(rows, vec![0, 1, 2, 3, 4]);
}

#[test]
fn empty_tiny_and_mismatched_inputs() {
    let p = GraspParams::default();
    for (w, h) in [(0, 0), (1, 1), (3, 0), (2, 2)] {
        let s = hand_scene(w, h, [1.0, 0.0]);
        let g = Grid::new(w, h, 0.0f32);
        let m = Mask::new(w, h, true);
        assert_eq!(grasp_candidates(&s, &g, &m, &m, &m, 1.0, &p), Ok(vec![]), "{w}x{h}");
    }
    let (s, height, ridges, contours, region) = column_scene();
    let none = Mask::new(21, 5, false);
    assert!(grasp_candidates(&s, &height, &none, &contours, &region, 1.5, &p).unwrap().is_empty());
    assert!(grasp_candidates(&s, &height, &ridges, &none, &region, 1.5, &p).unwrap().is_empty());
    assert!(grasp_candidates(&s, &height, &ridges, &contours, &none, 1.5, &p).unwrap().is_empty());
    let small = Mask::new(20, 5, true);
    assert!(grasp_candidates(&s, &height, &ridges, &contours, &small, 1.5, &p).is_err());
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(grasp_candidates(&s, &height, &ridges, &contours, &region, bad, &p).is_err());
    }
    let bad = GraspParams { min_height_mm: 0.0, ..p };
    assert!(grasp_candidates(&s, &height, &ridges, &contours, &region, 1.5, &bad).is_err());
}

#[test]
fn params_validation() {
    let ok = GraspParams::default();
    assert!(ok.validate().is_ok());
    assert!(GraspParams { max_height_mm: f64::INFINITY, ..ok.clone() }.validate().is_ok());
    for bad in [
        GraspParams { max_search_px: 0.5, ..ok.clone() },
        GraspParams { max_search_px: f64::NAN, ..ok.clone() },
        GraspParams { min_width_mm: -1.0, ..ok.clone() },
        GraspParams { min_width_mm: 90.0, ..ok.clone() },
        GraspParams { max_width_mm: f64::NAN, ..ok.clone() },
        GraspParams { min_height_mm: 0.0, ..ok.clone() },
        GraspParams { min_height_mm: f64::INFINITY, ..ok.clone() },
        GraspParams { max_height_mm: 1.0, ..ok.clone() },
    ] {
        assert!(bad.validate().is_err(), "{bad:?}");
    }
}

#[test]
fn max_curvature_direction_is_across_tilted_cylinders() {
    // z = -u^2 / (2 R) + g v with u = x cos t + y sin t, v = -x sin t + y cos t, at u = 9
    // (off the axis, sloped across it). With g = 0 the cylinder's axis is level and the
    // direction across it is +-(cos t, sin t). With g != 0 the rulings (zero curvature) climb
    // along v: the answer is the direction orthogonal to (-sin t, cos t) in the surface's
    // metric, which is not (cos t, sin t) in the image.
    let r = 30.0;
    for step in 0..24 {
        let t = (step as f64 * 15.0 + 2.0).to_radians();
        let (s, c) = t.sin_cos();
        for g in [0.0, 0.3] {
            let du = -9.0 / r; // dz/du
            let (zx, zy) = (du * c - g * s, du * s + g * c);
            let (zxx, zxy, zyy) = (-c * c / r, -c * s / r, -s * s / r);
            let (dx, dy) = max_curvature_direction(zx, zy, zxx, zxy, zyy);
            assert!(dx > 0.0 || (dx == 0.0 && dy > 0.0));
            assert!((dx.hypot(dy) - 1.0).abs() < 1e-12);
            if g == 0.0 {
                assert!((dx * s - dy * c).abs() < 1e-12, "{step}: ({dx}, {dy}) vs ({c}, {s})");
            }
            let ruling = [-s, c];
            let (e, f, gg) = (1.0 + zx * zx, zx * zy, 1.0 + zy * zy);
            let metric =
                dx * (e * ruling[0] + f * ruling[1]) + dy * (f * ruling[0] + gg * ruling[1]);
            assert!(metric.abs() < 1e-12, "{step}, g {g}: ({dx}, {dy})");
        }
    }
}

#[test]
fn max_curvature_direction_is_an_eigenvector_of_the_shape_operator() {
    let mut rng = SplitMix64::new(8);
    let mut r = || 2.0 * rng.next_f64() - 1.0;
    for _ in 0..1000 {
        let (zx, zy, zxx, zxy, zyy) = (r(), r(), 0.2 * r(), 0.2 * r(), 0.2 * r());
        let (dx, dy) = max_curvature_direction(zx, zy, zxx, zxy, zyy);
        let w = (1.0 + zx * zx + zy * zy).sqrt();
        let (e, f, g) = (1.0 + zx * zx, zx * zy, 1.0 + zy * zy);
        let (l, m, n) = (zxx / w, zxy / w, zyy / w);
        let (k1, k2) = principal_curvatures(zx, zy, zxx, zxy, zyy);
        if (k1 - k2).abs() < 1e-6 {
            continue; // near-umbilic: every direction is principal
        }
        let k = if k1.abs() >= k2.abs() { k1 } else { k2 };
        // II v = k I v, and v is unit.
        let res = [(l - k * e) * dx + (m - k * f) * dy, (m - k * f) * dx + (n - k * g) * dy];
        assert!(res[0].hypot(res[1]) < 1e-9, "{res:?}");
        assert!((dx.hypot(dy) - 1.0).abs() < 1e-12);
    }
    assert_eq!(max_curvature_direction(0.3, 0.1, 0.0, 0.0, 0.0), (1.0, 0.0)); // a plane
    assert_eq!(max_curvature_direction(0.0, 0.0, -0.1, 0.0, -0.1), (1.0, 0.0)); // umbilic
    assert!(max_curvature_direction(f64::NAN, 0.0, 0.1, 0.0, 0.0).0.is_nan());
}

/// Depth (mm) of the plane `n . p = offset` seen through `cam`.
fn plane_depth(cam: &Intrinsics, w: usize, h: usize, n: [f64; 3], offset: f64) -> Grid<f32> {
    Grid::from_fn(w, h, |x, y| {
        let ray = [(x as f64 - cam.cx) / cam.fx, (y as f64 - cam.cy) / cam.fy, 1.0];
        (offset / (n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2])) as f32
    })
}

#[test]
fn camera_point_and_normal_of_a_tilted_plane() {
    const W: usize = 160;
    const H: usize = 120;
    let cam = Intrinsics::default_for(W, H);
    let n = {
        let v = [0.3f64, -0.2, -1.0];
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / l)
    };
    let offset = n[2] * 900.0; // through (0, 0, 900)
    let mut depth = plane_depth(&cam, W, H, n, offset);
    for (x, y) in [(41, 60), (42, 61), (100, 30)] {
        depth[(x, y)] = f32::NAN;
    }
    for (x, y) in [(40, 60), (100, 30), (0, 0), (W - 1, H - 1), (80, 119)] {
        let ray = [(x as f64 - cam.cx) / cam.fx, (y as f64 - cam.cy) / cam.fy, 1.0];
        let z = offset / (n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2]);
        let want = cam.backproject(x as f64, y as f64, z);
        match camera_point(&depth, &cam, x, y) {
            Some(p) => {
                let err = (0..3).map(|k| (p[k] - want[k]).abs()).fold(0.0, f64::max);
                assert!(err <= 1e-6 * z, "({x}, {y}): {p:?} vs {want:?}");
            }
            None => assert!(depth[(x, y)].is_nan()),
        }
        let normal = surface_normal_camera(&depth, &cam, x, y, 3).unwrap();
        for k in 0..3 {
            assert!((normal[k] - n[k]).abs() < 1e-6, "({x}, {y}): {normal:?} vs {n:?}");
        }
    }
    assert!(camera_point(&depth, &cam, 100, 30).is_none());
    assert!(camera_point(&depth, &cam, W, 0).is_none());
}

#[test]
fn normals_need_three_non_collinear_points() {
    let cam = Intrinsics::default_for(20, 20);
    let mut depth = Grid::new(20, 20, f32::NAN);
    assert!(surface_normal_camera(&depth, &cam, 10, 10, 3).is_none());
    for x in 0..20 {
        depth[(x, 10)] = 700.0; // one row of a wall: a line in space
    }
    assert!(surface_normal_camera(&depth, &cam, 10, 10, 3).is_none());
    depth[(10, 11)] = 700.0;
    let n = surface_normal_camera(&depth, &cam, 10, 10, 3).unwrap();
    assert!((n[2] + 1.0).abs() < 1e-9, "{n:?}");
    assert!(surface_normal_camera(&depth, &cam, 10, 10, 0).is_none());
    assert!(surface_normal_camera(&depth, &cam, 20, 10, 3).is_none());
    assert!(surface_normal_camera(&Grid::new(0, 0, 1.0f32), &cam, 0, 0, 3).is_none());
    // A negative or zero depth is no point.
    assert!(camera_point(&Grid::new(1, 1, -5.0f32), &cam, 0, 0).is_none());
    assert!(camera_point(&Grid::new(1, 1, 0.0f32), &cam, 0, 0).is_none());
}
