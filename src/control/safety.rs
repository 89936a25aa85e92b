//! Safety rules applied to each command after the control law (which
//! already holds joints at their limits and saturates speed).
//!
//! - Minimum camera height above the table: predict the camera's height
//!   after q + q̇·dt; if it would go below the minimum while descending,
//!   remove the component of q̇ that lowers the camera (projection onto the
//!   null space of ż = g·q̇) and keep the rest.
//! - The result is re-checked against the joint limits and re-saturated,
//!   so this filter can only make the command safer.
//! - Non-finite values anywhere mean a fault, never a command.

use nalgebra::SVector;

use crate::kinematics::{Arm, JointLimits, OMX_JOINTS};

/// What the filter did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Filtered {
    /// The command to send, rad/s.
    pub qdot: [f64; OMX_JOINTS],
    /// The minimum-height rule changed the command.
    pub min_height: bool,
    /// The command had to be zeroed to respect a joint limit.
    pub limit_hold: bool,
    /// The command was scaled down to the speed limit.
    pub saturated: bool,
}

/// Apply the minimum camera height and re-check limits and speeds.
pub fn filter(
    arm: &Arm<OMX_JOINTS>,
    limits: &JointLimits<OMX_JOINTS>,
    limit_margin: f64,
    min_camera_height: f64,
    q: &[f64; OMX_JOINTS],
    qdot: &[f64; OMX_JOINTS],
    dt: f64,
) -> Filtered {
    let mut out = Filtered {
        qdot: *qdot,
        ..Filtered::default()
    };
    let next: [f64; OMX_JOINTS] = std::array::from_fn(|i| q[i] + qdot[i] * dt);
    let z_next = arm.camera_pose(&next).translation.vector.z;
    if z_next < min_camera_height {
        // ż of the camera origin (base frame) = g · q̇, g = e_zᵀ Rc J_lin.
        let (j0, pose) = arm.jacobians(q);
        let jc = arm.camera_from_base(&j0, &pose);
        let rz = pose.camera.rotation.matrix().row(2).transpose();
        let g = SVector::<f64, OMX_JOINTS>::from_fn(|j, _| {
            rz.dot(&jc.fixed_view::<3, 1>(0, j).into_owned())
        });
        let v = SVector::<f64, OMX_JOINTS>::from_column_slice(qdot);
        let zdot = g.dot(&v);
        let gg = g.norm_squared();
        if zdot < 0.0 {
            out.min_height = true;
            let v2 = if gg > 1e-12 {
                v - g * (zdot / gg)
            } else {
                v * 0.0
            };
            out.qdot = std::array::from_fn(|i| v2[i]);
        }
    }
    // Limits: a joint that would cross (into the margin) moving outward.
    for (i, (&v, &qi)) in out.qdot.iter().zip(q).enumerate() {
        let n = qi + v * dt;
        let hi = limits.upper()[i] - limit_margin;
        let lo = limits.lower()[i] + limit_margin;
        if (v > 0.0 && n > hi) || (v < 0.0 && n < lo) {
            out.limit_hold = true;
        }
    }
    if out.limit_hold && out.min_height {
        // The projected command would cross a limit: stop rather than
        // trade one rule for another.
        out.qdot = [0.0; OMX_JOINTS];
    }
    let mut scale = 1.0f64;
    for i in 0..OMX_JOINTS {
        let a = out.qdot[i].abs();
        let m = limits.max_speed()[i];
        if a > m {
            scale = scale.min(m / a);
        }
    }
    if scale < 1.0 {
        out.saturated = true;
        for v in &mut out.qdot {
            *v *= scale;
        }
    }
    out
}

/// True when every value is finite.
pub fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Error-diffusion quantiser for Goal Velocity: the XM430 takes goals in
/// 0.229 rev/min units (0.024 rad/s), far coarser than the rates IBVS asks
/// for near the goal (≈ 0.001 rad/s at 1 px), which would simply round to 0
/// and stall the arm several pixels short. Carrying each cycle's rounding
/// residual into the next makes the *average* rate exact (position error
/// bounded by half a unit × one period, ≈ 6·10⁻⁵ rad).
#[derive(Debug, Clone)]
pub struct Dither {
    unit: f64,
    residual: [f64; OMX_JOINTS],
}

impl Dither {
    /// Quantiser with `unit` rad/s per register step.
    pub fn new(unit: f64) -> Self {
        Self {
            unit,
            residual: [0.0; OMX_JOINTS],
        }
    }

    /// Forget the residual (whenever the command is forced to zero).
    pub fn reset(&mut self) {
        self.residual = [0.0; OMX_JOINTS];
    }

    /// The rate to send: a whole number of units, carrying the remainder.
    pub fn quantise(&mut self, qdot: &[f64; OMX_JOINTS]) -> [f64; OMX_JOINTS] {
        std::array::from_fn(|i| {
            let want = qdot[i] / self.unit + self.residual[i];
            let n = want.round();
            // Bounded so a long saturation cannot wind the residual up.
            self.residual[i] = (want - n).clamp(-1.0, 1.0);
            n * self.unit
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn descending_camera_is_stopped_at_min_height_but_may_rise() {
        let arm = Arm::open_manipulator_x();
        let limits = JointLimits::open_manipulator_x();
        let q = [0.0, 0.0, -0.4, 1.6];
        let z = arm.camera_pose(&q).translation.vector.z;
        // Joint 2 positive pitches the arm down: find the descending sign.
        let dz = arm
            .camera_pose(&[0.0, 0.01, -0.4, 1.6])
            .translation
            .vector
            .z
            - z;
        assert!(dz < 0.0);
        let down = [0.0, 0.5, 0.0, 0.0];
        let f = filter(&arm, &limits, 0.01, z + 0.001, &q, &down, 0.005);
        assert!(f.min_height);
        let (j0, pose) = arm.jacobians(&q);
        let jc = arm.camera_from_base(&j0, &pose);
        let v = jc * SVector::<f64, 4>::from_column_slice(&f.qdot);
        let zdot = (pose.camera.rotation * v.fixed_rows::<3>(0)).z;
        assert!(zdot.abs() < 1e-9, "no descent left: {zdot}");
        let up = [0.0, -0.5, 0.0, 0.0];
        let f = filter(&arm, &limits, 0.01, z + 0.001, &q, &up, 0.005);
        assert!(!f.min_height && f.qdot == up);
    }

    #[test]
    fn dither_average_is_exact() {
        let mut d = Dither::new(0.024);
        let mut sum = 0.0;
        for _ in 0..1000 {
            let out = d.quantise(&[0.001, -0.03, 0.0, 0.5]);
            for (i, o) in out.iter().enumerate() {
                let n = o / 0.024;
                assert!((n - n.round()).abs() < 1e-9, "joint {i}: whole units");
            }
            sum += out[0];
        }
        assert!((sum / 1000.0 - 0.001).abs() < 0.024 / 1000.0);
    }
}
