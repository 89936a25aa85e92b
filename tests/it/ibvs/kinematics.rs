//! Forward kinematics and Jacobians against geometry and finite differences.

use ibvsd::kinematics::{Arm, Chain, DhRow, JointLimits, Pose};
use nalgebra::{Matrix3, SMatrix, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_q(rng: &mut ChaCha8Rng, lim: &JointLimits<4>) -> [f64; 4] {
    std::array::from_fn(|i| rng.random_range(lim.lower()[i]..lim.upper()[i]))
}

#[test]
fn tool_tip_at_zero_joints_is_the_documented_point() {
    let p = Chain::open_manipulator_x()
        .forward(&[0.0; 4])
        .translation
        .vector;
    let want = Vector3::new(0.274, 0.0, 0.2048);
    assert!((p - want).norm() < 5e-4, "tool tip {p:?}");
}

#[test]
fn positive_pitch_joints_move_the_tip_down() {
    let chain = Chain::open_manipulator_x();
    let z0 = chain.forward(&[0.0; 4]).translation.z;
    for j in 1..4 {
        let mut q = [0.0; 4];
        q[j] = 0.1;
        assert!(chain.forward(&q).translation.z < z0, "joint {j}");
    }
}

/// The twist (v; ω) of `b` relative to `a`, divided by `h`, expressed in
/// the base frame (`in_body = false`) or in `a`'s axes.
fn fd_twist(plus: &Pose, minus: &Pose, h: f64) -> ([f64; 3], [f64; 3]) {
    let v = (plus.translation.vector - minus.translation.vector) / (2.0 * h);
    let dr: Matrix3<f64> = (plus.rotation.matrix() - minus.rotation.matrix()) / (2.0 * h);
    let mid = (plus.rotation.matrix() + minus.rotation.matrix()) * 0.5;
    let w = dr * mid.transpose(); // [ω]× in base axes
    ([v.x, v.y, v.z], [w[(2, 1)], w[(0, 2)], w[(1, 0)]])
}

fn assert_cols_close(what: &str, got: &SMatrix<f64, 6, 4>, fd: &SMatrix<f64, 6, 4>, q: &[f64; 4]) {
    let scale = fd.abs().max().max(1e-3);
    let err = (got - fd).abs().max();
    assert!(
        err < 1e-6 * scale,
        "{what} at {q:?}: max error {err:e} (scale {scale})"
    );
}

#[test]
fn base_jacobian_matches_finite_differences_of_fk() {
    let arm = Arm::open_manipulator_x();
    let lim = JointLimits::open_manipulator_x();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let h = 1e-6;
    for _ in 0..100 {
        let q = random_q(&mut rng, &lim);
        let j = arm.jacobian_base(&q);
        let mut fd = SMatrix::<f64, 6, 4>::zeros();
        for i in 0..4 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let (v, w) = fd_twist(&arm.chain.forward(&qp), &arm.chain.forward(&qm), h);
            for r in 0..3 {
                fd[(r, i)] = v[r];
                fd[(r + 3, i)] = w[r];
            }
        }
        assert_cols_close("J_base", &j, &fd, &q);
    }
}

#[test]
fn camera_jacobian_matches_finite_differences_of_camera_pose() {
    let arm = Arm::open_manipulator_x();
    let lim = JointLimits::open_manipulator_x();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let h = 1e-6;
    for _ in 0..100 {
        let q = random_q(&mut rng, &lim);
        let j = arm.jacobian_camera(&q);
        let rct = arm.camera_pose(&q).rotation.matrix().transpose();
        let mut fd = SMatrix::<f64, 6, 4>::zeros();
        for i in 0..4 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let (v, w) = fd_twist(&arm.camera_pose(&qp), &arm.camera_pose(&qm), h);
            // Camera-origin velocity and angular velocity, in camera axes.
            let vc = rct * Vector3::from(v);
            let wc = rct * Vector3::from(w);
            for r in 0..3 {
                fd[(r, i)] = vc[r];
                fd[(r + 3, i)] = wc[r];
            }
        }
        assert_cols_close("J_camera", &j, &fd, &q);
    }
}

#[test]
fn generic_chain_length_works() {
    // A planar 2-link arm: tip at (l1 c1 + l2 c12, l1 s1 + l2 s12, 0).
    let row = |a| DhRow {
        a,
        alpha: 0.0,
        d: 0.0,
        theta_offset: 0.0,
    };
    let chain = Chain::new([row(0.3), row(0.2)], [1.0, 1.0]).expect("chain");
    let q = [0.4, -0.9];
    let p = chain.forward(&q).translation.vector;
    let want = Vector3::new(
        0.3 * q[0].cos() + 0.2 * (q[0] + q[1]).cos(),
        0.3 * q[0].sin() + 0.2 * (q[0] + q[1]).sin(),
        0.0,
    );
    assert!((p - want).norm() < 1e-12);
    let j = chain.jacobian_base(&q);
    assert!((j[(0, 1)] + 0.2 * (q[0] + q[1]).sin()).abs() < 1e-12);
    assert_eq!(j[(5, 0)], 1.0);
}

#[test]
fn joint_signs_flip_the_jacobian_columns() {
    let omx = Chain::open_manipulator_x();
    let mut signs = *omx.signs();
    signs[2] = -signs[2];
    let flipped = Chain::new(*omx.rows(), signs).expect("chain");
    let q = [0.1, 0.2, 0.3, 0.4];
    let mut qf = q;
    qf[2] = -q[2];
    let (a, b) = (omx.jacobian_base(&q), flipped.jacobian_base(&qf));
    assert!((a.column(2) + b.column(2)).norm() < 1e-12);
    assert!((a.column(1) - b.column(1)).norm() < 1e-12);
}
