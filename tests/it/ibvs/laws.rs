//! Interaction matrix, pseudo-inverse, gains, depth policies and corner
//! matching against first principles.

use ibvsd::ibvs::interaction::{interaction_px, interaction_px4, point_interaction_px};
use ibvsd::ibvs::law::{paper_twist, twist_law_dyn};
use ibvsd::ibvs::{Damping, Gain, Intrinsics, Plane, damped_solve, match_cyclic};
use ibvsd::kinematics::Pose;
use nalgebra::{DMatrix, DVector, Rotation3, SMatrix, SVector, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Camera pose after moving with body twist (v; ω) in camera axes for time h.
fn moved(cam: &Pose, twist: &[f64; 6], h: f64) -> Pose {
    let v = Vector3::new(twist[0], twist[1], twist[2]);
    let w = Vector3::new(twist[3], twist[4], twist[5]);
    // First-order SE(3) step; its O(h²) error is even in h and cancels in
    // central differences.
    let delta = Pose::from_parts(Translation3::from(v * h), Rotation3::new(w * h));
    cam * delta
}

fn looking_down() -> Pose {
    // Camera 0.2 m above the table, z down, slightly tilted.
    let r = Rotation3::from_euler_angles(std::f64::consts::PI + 0.1, 0.05, 0.3);
    Pose::from_parts(Translation3::new(0.26, 0.01, 0.2), r)
}

fn target() -> [Vector3<f64>; 4] {
    [
        Vector3::new(0.2375, -0.025, 0.0),
        Vector3::new(0.3025, -0.025, 0.0),
        Vector3::new(0.3025, 0.025, 0.0),
        Vector3::new(0.2375, 0.025, 0.0),
    ]
}

fn observe(k: &Intrinsics, cam: &Pose) -> ([f64; 8], [f64; 4]) {
    let mut s = [0.0; 8];
    let mut z = [0.0; 4];
    for (i, p) in target().iter().enumerate() {
        let (px, zi) = k.project(cam, p).expect("visible");
        s[2 * i] = px[0];
        s[2 * i + 1] = px[1];
        z[i] = zi;
    }
    (s, z)
}

#[test]
fn interaction_matrix_matches_finite_differences_of_projection() {
    let k = Intrinsics::zed_mini_320x180();
    let cam = looking_down();
    let (s, z) = observe(&k, &cam);
    let l = interaction_px4(&k, &s, &z);
    let h = 1e-6;
    for c in 0..6 {
        let mut tw = [0.0; 6];
        tw[c] = 1.0;
        let (sp, _) = observe(&k, &moved(&cam, &tw, h));
        let (sm, _) = observe(&k, &moved(&cam, &tw, -h));
        let scale = l.column(c).abs().max();
        for r in 0..8 {
            let fd = (sp[r] - sm[r]) / (2.0 * h);
            assert!(
                (fd - l[(r, c)]).abs() <= 1e-6 * scale,
                "L[{r},{c}] = {} vs fd {fd}",
                l[(r, c)]
            );
        }
    }
    // Dynamic-size version agrees, and rejects bad input.
    let pts: Vec<[f64; 2]> = (0..4).map(|i| [s[2 * i], s[2 * i + 1]]).collect();
    let ld = interaction_px(&k, &pts, &z).expect("dyn");
    assert_eq!(ld.nrows(), 8);
    assert!(
        (ld - DMatrix::from_iterator(8, 6, l.iter().copied()))
            .abs()
            .max()
            < 1e-12
    );
    assert!(interaction_px(&k, &pts, &z[..3]).is_err());
    assert!(interaction_px(&k, &pts, &[0.1, -0.2, 0.1, 0.1]).is_err());
    // One point.
    let p1 = point_interaction_px(&k, [s[0], s[1]], z[0]);
    assert_eq!(p1.row(0), l.row(0));
}

#[test]
fn free_flying_camera_error_shrinks_by_one_minus_lambda_dt() {
    let k = Intrinsics::zed_mini_320x180();
    let goal_cam = looking_down();
    let (s_star, _) = observe(&k, &goal_cam);
    let start = moved(&goal_cam, &[0.01, -0.008, 0.015, 0.05, -0.04, 0.08], 1.0);
    let (lambda, dt) = (1.0, 0.01);
    let mut cam = start;
    let (s0, _) = observe(&k, &cam);
    let mut prev = norm(&s0, &s_star);
    let e0 = prev;
    assert!(e0 > 5.0, "initial error {e0}");
    for step in 0..600 {
        let (s, z) = observe(&k, &cam);
        let e = SVector::<f64, 8>::from_fn(|i, _| s_star[i] - s[i]);
        let l = interaction_px4(&k, &s, &z);
        let (v, info) = paper_twist(&l, &e, lambda, &Damping::default()).expect("law");
        assert!(!info.damped && info.cond.is_finite());
        cam = moved(&cam, &[v[0], v[1], v[2], v[3], v[4], v[5]], dt);
        let (s1, _) = observe(&k, &cam);
        let now = norm(&s1, &s_star);
        let ratio = now / prev;
        assert!(
            (ratio - (1.0 - lambda * dt)).abs() < 0.1 * lambda * dt,
            "step {step}: ratio {ratio}"
        );
        prev = now;
    }
    let expected = e0 * (1.0 - lambda * dt).powi(600);
    assert!(
        (prev / expected - 1.0).abs() < 0.1,
        "final error {prev} vs {expected}"
    );
    // Same through the dynamic-size law.
    let (s, z) = observe(&k, &start);
    let pts: Vec<[f64; 2]> = (0..4).map(|i| [s[2 * i], s[2 * i + 1]]).collect();
    let ld = interaction_px(&k, &pts, &z).expect("L");
    let e = DVector::from_iterator(8, (0..8).map(|i| s_star[i] - s[i]));
    let (vd, _) = twist_law_dyn(&ld, &e, lambda, &Damping::default()).expect("dyn law");
    let es = SVector::<f64, 8>::from_fn(|i, _| e[i]);
    let (vs, _) = paper_twist(
        &interaction_px4(&k, &s, &z),
        &es,
        lambda,
        &Damping::default(),
    )
    .expect("law");
    assert!((vd - DVector::from_iterator(6, vs.iter().copied())).norm() < 1e-12);
}

fn norm(a: &[f64; 8], b: &[f64; 8]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn pinv_is_plain_moore_penrose_when_well_conditioned() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..50 {
        let a = SMatrix::<f64, 8, 4>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let b = SVector::<f64, 8>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let (x, info) = damped_solve(a, &b, 0, &Damping::default()).expect("solve");
        let want = a.pseudo_inverse(1e-15).expect("pinv") * b;
        assert!((x - want).norm() < 1e-12 * want.norm().max(1.0));
        assert!(!info.damped);
        let sv = a.singular_values();
        assert!((info.cond - sv.max() / sv.min()).abs() < 1e-9 * info.cond);
    }
}

#[test]
fn pinv_damps_near_singularity_and_reports_condition() {
    // Two nearly parallel columns: plain pinv gives a huge solution.
    let eps = 1e-9;
    let a = SMatrix::<f64, 3, 2>::new(1.0, 1.0, 0.0, eps, 0.0, 0.0);
    let b = SVector::<f64, 3>::new(0.0, 1.0, 0.0);
    let (x, info) = damped_solve(a, &b, 0, &Damping { max_condition: 1e3 }).expect("solve");
    assert!(info.damped);
    assert!(info.cond > 1e8, "cond {}", info.cond);
    assert!(x.norm() < 1e4, "damped solution stays bounded: {x:?}");
    // A zeroed (held) column is structural: not counted as singular.
    let a = SMatrix::<f64, 3, 2>::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (x, info) = damped_solve(
        a,
        &SVector::<f64, 3>::new(2.0, 1.0, 0.0),
        1,
        &Damping::default(),
    )
    .expect("solve");
    assert_eq!(info.cond, 1.0);
    assert!((x - SVector::<f64, 2>::new(2.0, 0.0)).norm() < 1e-12);
    // Unexpected rank loss is reported as infinite condition.
    let (_, info) = damped_solve(
        a,
        &SVector::<f64, 3>::new(2.0, 1.0, 0.0),
        0,
        &Damping::default(),
    )
    .expect("solve");
    assert!(info.cond.is_infinite());
    // Non-finite input is an error, not a panic.
    let bad = SMatrix::<f64, 3, 2>::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
    assert!(damped_solve(bad, &SVector::<f64, 3>::zeros(), 0, &Damping::default()).is_err());
}

#[test]
fn adaptive_gain_follows_visp_formula() {
    let g = Gain::Adaptive {
        lambda_0: 4.0,
        lambda_inf: 0.4,
        slope_0: 30.0,
    };
    assert!((g.at(0.0) - 4.0).abs() < 1e-12);
    assert!((g.at(1e6) - 0.4).abs() < 1e-12);
    let h = 1e-7;
    let slope = (g.at(h) - g.at(0.0)) / h;
    assert!((slope + 30.0).abs() < 1e-3, "slope {slope}");
    let mut last = f64::INFINITY;
    for i in 0..100 {
        let l = g.at(f64::from(i) * 0.01);
        assert!(l <= last);
        last = l;
    }
    assert_eq!(Gain::Constant(0.7).at(123.0), 0.7);
}

#[test]
fn plane_depths_equal_true_depths() {
    let k = Intrinsics::zed_mini_720p();
    let cam = looking_down();
    let (s, z) = observe(&k, &cam);
    let plane = Plane::horizontal(0.0);
    for i in 0..4 {
        let x = k.pixel_to_normalized([s[2 * i], s[2 * i + 1]]);
        let d = plane.depth_along(&cam, x).expect("hits");
        assert!((d - z[i]).abs() < 1e-12, "point {i}: {d} vs {z:?}");
    }
    // A plane behind the camera is not hit.
    assert!(
        Plane::horizontal(1.0)
            .depth_along(&cam, [0.0, 0.0])
            .is_none()
    );
    assert!(Plane::new(Vector3::zeros(), 0.0).is_err());
}

#[test]
fn normalized_and_relative_coordinates_round_trip() {
    let k = Intrinsics::zed_mini_320x180();
    let p = [200.25, 33.5];
    let n = k.pixel_to_normalized(p);
    assert!((n[0] - (200.25 - k.u0) / k.fx).abs() < 1e-15);
    let back = k.normalized_to_pixel(n);
    assert!((back[0] - p[0]).abs() < 1e-12 && (back[1] - p[1]).abs() < 1e-12);
    let r = k.pixel_to_relative(p);
    assert!((r[0] - 200.25 / 320.0).abs() < 1e-15);
    assert_eq!(k.relative_to_pixel(r), p);
    assert!(Intrinsics::new(-1.0, 1.0, 0.0, 0.0, 10, 10).is_err());
    assert!(Intrinsics::new(1.0, 1.0, f64::NAN, 0.0, 10, 10).is_err());
}

#[test]
fn corner_matching_keeps_physical_identity() {
    let prev = [[10.0, 10.0], [50.0, 12.0], [52.0, 40.0], [11.0, 42.0]];
    // The detector relabels after the target rotated past the diagonal.
    for shift in 0..4 {
        let moved: [[f64; 2]; 4] = std::array::from_fn(|i| [prev[i][0] + 1.5, prev[i][1] - 0.7]);
        let detected: [[f64; 2]; 4] = std::array::from_fn(|i| moved[(i + 4 - shift) % 4]);
        let (matched, s) = match_cyclic(&prev, &detected);
        assert_eq!(matched, moved);
        assert_eq!(s, shift);
    }
}
