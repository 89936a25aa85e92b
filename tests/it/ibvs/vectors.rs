//! Reproduce the independent reference vectors (ibvs_cases.json, computed
//! by an implementation cross-checked against ViSP 3.5) to 1e-9 relative.
//!
//! "Relative" is per quantity: |a − b| ≤ 1e-9 · max(|b|, max|B|) where B
//! is the whole matrix/vector the entry belongs to, so entries that are
//! round-off zeros (1e-19 next to 0.2) are judged on the quantity's scale.

use ibvsd::ibvs::interaction::interaction_px4;
use ibvsd::ibvs::law::{paper_law, task_law};
use ibvsd::ibvs::{
    Controller, ControllerConfig, Damping, DepthPolicy, FeatureSpace, Gain, Goal,
    InteractionVariant, Intrinsics, Law, StepOutput,
};
use ibvsd::kinematics::{Arm, CameraMount, Chain, JointLimits};
use nalgebra::{SMatrix, SVector};
use serde_json::Value;

const TOL: f64 = 1e-9;

fn load() -> Value {
    let local = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/ibvs_cases.json");
    let shared = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/vectors/ibvs_cases.json"
    );
    let text = std::fs::read_to_string(local)
        .or_else(|_| std::fs::read_to_string(shared))
        .expect("ibvs_cases.json in tests/data or ../shared/vectors");
    serde_json::from_str(&text).expect("valid JSON")
}

fn vecf(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn matf(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().expect("rows").iter().map(vecf).collect()
}

fn arr<const N: usize>(v: &Value) -> [f64; N] {
    vecf(v).try_into().expect("length")
}

fn close(what: &str, case: usize, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "case {case} {what}: length");
    let scale = want.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let tol = TOL * w.abs().max(scale);
        assert!(
            (g - w).abs() <= tol,
            "case {case} {what}[{i}]: got {g:e}, want {w:e} (diff {:e})",
            (g - w).abs()
        );
    }
}

fn close_mat<const R: usize, const C: usize>(
    what: &str,
    case: usize,
    got: &SMatrix<f64, R, C>,
    want: &Value,
) {
    let w = matf(want);
    assert_eq!(w.len(), R, "case {case} {what}: rows");
    let flat_w: Vec<f64> = w.into_iter().flatten().collect();
    let flat_g: Vec<f64> = (0..R)
        .flat_map(|r| (0..C).map(move |c| got[(r, c)]))
        .collect();
    close(what, case, &flat_g, &flat_w);
}

struct Case {
    arm: Arm<4>,
    k: Intrinsics,
    q: [f64; 4],
    s: [f64; 8],
    s_star: [f64; 8],
    z: [f64; 4],
    z_star: [f64; 4],
    lambda: f64,
}

fn case(c: &Value) -> Case {
    let omx = Chain::open_manipulator_x();
    let signs: [f64; 4] = arr(&c["joint_signs"]);
    let chain = Chain::new(*omx.rows(), signs).expect("chain");
    let tc = matf(&c["T_tool_cam"]);
    let m: [[f64; 4]; 4] = std::array::from_fn(|r| std::array::from_fn(|col| tc[r][col]));
    let mount = CameraMount::from_homogeneous(&m).expect("mount");
    let i = &c["intrinsics"];
    let f = |k: &str| i[k].as_f64().expect("intrinsic");
    let k = Intrinsics::new(
        f("fx"),
        f("fy"),
        f("u0"),
        f("v0"),
        i["width"].as_u64().expect("w") as u32,
        i["height"].as_u64().expect("h") as u32,
    )
    .expect("intrinsics");
    Case {
        arm: Arm { chain, mount },
        k,
        q: arr(&c["q"]),
        s: arr(&c["s_px"]),
        s_star: arr(&c["s_star_px"]),
        z: arr(&c["Z"]),
        z_star: arr(&c["Z_star"]),
        lambda: c["lambda"].as_f64().expect("lambda"),
    }
}

fn pose_rows(p: &ibvsd::kinematics::Pose) -> SMatrix<f64, 4, 4> {
    p.to_homogeneous()
}

#[test]
fn all_cases_reproduce_fk_jacobians_and_interaction_matrix() {
    let data = load();
    let cases = data["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 24);
    for (n, c) in cases.iter().enumerate() {
        let cs = case(c);
        let pose = cs.arm.forward(&cs.q);
        close_mat(
            "tool_pose_base",
            n,
            &pose_rows(&pose.tool),
            &c["tool_pose_base"],
        );
        close_mat(
            "camera_pose_base",
            n,
            &pose_rows(&pose.camera),
            &c["camera_pose_base"],
        );
        close_mat("J_base", n, &cs.arm.jacobian_base(&cs.q), &c["J_base"]);
        close_mat(
            "J_camera",
            n,
            &cs.arm.jacobian_camera(&cs.q),
            &c["J_camera"],
        );
        close_mat(
            "L_px_current",
            n,
            &interaction_px4(&cs.k, &cs.s, &cs.z),
            &c["L_px_current"],
        );
        // The features are the projections of the target corners (in the
        // file's order), with the file's depths.
        for (i, p) in matf(&c["target_corners_base"]).iter().enumerate() {
            let (px, z) =
                cs.k.project(&pose.camera, &nalgebra::Vector3::new(p[0], p[1], p[2]))
                    .expect("visible");
            close(
                "projection",
                n,
                &[px[0], px[1], z],
                &[cs.s[2 * i], cs.s[2 * i + 1], cs.z[i]],
            );
        }
    }
}

#[test]
fn scaled_intrinsics_match_the_file() {
    let data = load();
    let full = Intrinsics::zed_mini_720p();
    let small = Intrinsics::zed_mini_320x180();
    for c in data["cases"].as_array().expect("cases") {
        let k = case(c).k;
        let want = if k.width == 320 { small } else { full };
        close(
            "intrinsics",
            0,
            &[k.fx, k.fy, k.u0, k.v0],
            &[want.fx, want.fy, want.u0, want.v0],
        );
    }
    assert_eq!(full.scaled_to(320, 180).expect("scale"), small);
}

fn variant_of(name: &str) -> InteractionVariant {
    match name {
        "current" => InteractionVariant::Current,
        "desired" => InteractionVariant::Desired,
        "mean" => InteractionVariant::Mean,
        other => panic!("unknown variant {other}"),
    }
}

/// One step of a controller made with `config` on case `cs`, with the
/// case's measured depths and gain.
fn controller_step(cs: &Case, limits: JointLimits<4>, config: ControllerConfig) -> StepOutput {
    let config = ControllerConfig {
        depth: DepthPolicy::Measured,
        gain: Gain::Constant(cs.lambda),
        ..config
    };
    let mut ctl = Controller::new(cs.arm, cs.k, limits, config).expect("controller");
    let goal = Goal {
        s_star: cs.s_star,
        z_star: cs.z_star,
    };
    ctl.step(&cs.q, &cs.s, &goal, Some(&cs.z), 0.005)
        .expect("step")
}

fn law_of(name: &str) -> Law {
    match name {
        "task" => Law::Task,
        "paper" => Law::Paper,
        other => panic!("unknown law {other}"),
    }
}

#[test]
fn all_cases_reproduce_both_laws_for_all_variants() {
    let data = load();
    let free = JointLimits::new([-100.0; 4], [100.0; 4], [1e9; 4]).expect("limits");
    let mut checked = 0;
    for (n, c) in data["cases"].as_array().expect("cases").iter().enumerate() {
        let cs = case(c);
        let jc = cs.arm.jacobian_camera(&cs.q);
        let e = SVector::<f64, 8>::from_fn(|i, _| cs.s_star[i] - cs.s[i]);
        let lc = interaction_px4(&cs.k, &cs.s, &cs.z);
        let ld = interaction_px4(&cs.k, &cs.s_star, &cs.z_star);
        for (key, want) in c["pixel_laws"].as_object().expect("laws") {
            let (law, var) = key.split_once('/').expect("law/variant");
            let l = match variant_of(var) {
                InteractionVariant::Current => lc,
                InteractionVariant::Desired => ld,
                InteractionVariant::Mean => (lc + ld) * 0.5,
            };
            let d = Damping::default();
            let sol = match law_of(law) {
                Law::Task => task_law(&l, &jc, &e, cs.lambda, &[false; 4], &d),
                Law::Paper => paper_law(&l, &jc, &e, cs.lambda, &[false; 4], &d),
            }
            .expect("law");
            assert!(
                !sol.info.damped,
                "case {n} {key}: reference cases are well-conditioned"
            );
            close(
                &format!("{key} qdot"),
                n,
                sol.qdot.as_slice(),
                &vecf(&want["qdot"]),
            );
            close(
                &format!("{key} twist"),
                n,
                sol.twist.as_slice(),
                &vecf(&want["camera_twist"]),
            );

            // The same through the controller entry point.
            let out = controller_step(
                &cs,
                free,
                ControllerConfig {
                    law: law_of(law),
                    variant: variant_of(var),
                    ..ControllerConfig::default()
                },
            );
            close(
                &format!("{key} step qdot"),
                n,
                &out.qdot,
                &vecf(&want["qdot"]),
            );
            assert!(!out.saturated && out.held == [false; 4]);
            checked += 1;
        }
        if let Some(visp) = c
            .get("normalized_task_law_as_visp")
            .and_then(Value::as_object)
        {
            for (key, want) in visp {
                let (_, var) = key.split_once('/').expect("law/variant");
                let out = controller_step(
                    &cs,
                    free,
                    ControllerConfig {
                        law: Law::Task,
                        variant: variant_of(var),
                        features: FeatureSpace::Normalized,
                        ..ControllerConfig::default()
                    },
                );
                close(&format!("visp {key}"), n, &out.qdot, &vecf(want));
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 24 * 9);
}
