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
//!
//! [`guarded`] adds the first-run guards of `[safety]` (see [`Guards`]):
//! a speed scale on every cap, the minimum camera height measured from
//! the calibrated table plane, a Cartesian box for the camera origin, and
//! limits on the camera's linear/angular speed and acceleration. Every
//! guard either removes the offending component (position constraints:
//! the command is projected onto the constraint's face, so the camera may
//! slide along a wall but never cross it; if that is not possible it is
//! held) or scales the command as a whole (speeds, accelerations), so the
//! direction is kept. Position guards come last but one: a smoothness
//! limit never pushes the camera through a wall. Stopping (zero) is always
//! allowed, whatever the acceleration limit says.

use nalgebra::{Matrix3x4, SVector, Vector3};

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

/// The first-run guards of `[safety]`, in the loop's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guards {
    /// Unit normal of the table plane, base frame.
    pub table_normal: [f64; 3],
    /// Plane offset along the normal, m.
    pub table_offset: f64,
    /// Minimum camera height above the plane, m.
    pub min_height: f64,
    /// Box the camera origin stays in (base frame), or none.
    pub workspace: Option<[[f64; 3]; 2]>,
    /// Multiplies every speed cap, (0, 1].
    pub speed_scale: f64,
    /// Camera linear speed cap, m/s (already scaled), or none.
    pub max_speed: Option<f64>,
    /// Camera angular speed cap, rad/s (already scaled), or none.
    pub max_rate: Option<f64>,
    /// Camera linear acceleration cap, m/s², or none.
    pub max_accel: Option<f64>,
    /// Camera angular acceleration cap, rad/s², or none.
    pub max_angular_accel: Option<f64>,
}

impl Guards {
    /// Only the minimum height over z = 0 (what [`filter`] applies).
    pub fn min_height_only(min_height: f64) -> Self {
        Self {
            table_normal: [0.0, 0.0, 1.0],
            table_offset: 0.0,
            min_height,
            workspace: None,
            speed_scale: 1.0,
            max_speed: None,
            max_rate: None,
            max_accel: None,
            max_angular_accel: None,
        }
    }

    /// From a validated `[safety]` section.
    pub fn from_config(s: &crate::config::SafetyConfig) -> Self {
        Self {
            table_normal: s.table_normal,
            table_offset: s.table_offset_m,
            min_height: s.min_camera_height_m,
            workspace: s.workspace_box,
            speed_scale: s.speed_scale,
            max_speed: s.max_camera_speed_m_s.map(|v| v * s.speed_scale),
            max_rate: s.max_camera_rate_rad_s.map(|v| v * s.speed_scale),
            max_accel: s.max_camera_accel_m_s2,
            max_angular_accel: s.max_camera_angular_accel_rad_s2,
        }
    }
}

/// What the guards remember between cycles: the command last sent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GuardState {
    last_sent: [f64; OMX_JOINTS],
}

impl GuardState {
    /// Record the command actually written this cycle (zero when holding),
    /// the reference of the next cycle's acceleration limit.
    pub fn sent(&mut self, qdot: &[f64; OMX_JOINTS]) {
        self.last_sent = *qdot;
    }
}

/// What [`guarded`] did, beyond [`Filtered`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Guarded {
    /// The command and the classic flags.
    pub filtered: Filtered,
    /// The workspace box removed a component or held the arm.
    pub workspace: bool,
    /// A camera speed cap scaled the command.
    pub twist_limited: bool,
    /// A camera acceleration cap scaled the change of command.
    pub accel_limited: bool,
}

/// Base-frame linear (rows 0–2) and angular (3–5) velocity of the camera
/// per joint rate.
fn camera_jacobian_base(
    arm: &Arm<OMX_JOINTS>,
    q: &[f64; OMX_JOINTS],
) -> (Matrix3x4<f64>, Matrix3x4<f64>) {
    let (j0, pose) = arm.jacobians(q);
    let jc = arm.camera_from_base(&j0, &pose);
    let r = pose.camera.rotation.matrix();
    let lin = r * jc.fixed_view::<3, 4>(0, 0);
    let ang = r * jc.fixed_view::<3, 4>(3, 0);
    (lin, ang)
}

/// The guards on one command: acceleration, position constraints (plane
/// height, box), joint limits, then joint and camera speed caps. See the
/// module docs for the order and why.
#[allow(clippy::too_many_arguments)]
pub fn guarded(
    arm: &Arm<OMX_JOINTS>,
    limits: &JointLimits<OMX_JOINTS>,
    limit_margin: f64,
    guards: &Guards,
    state: &GuardState,
    q: &[f64; OMX_JOINTS],
    qdot: &[f64; OMX_JOINTS],
    dt: f64,
) -> Guarded {
    let mut out = Guarded::default();
    let (lin, ang) = camera_jacobian_base(arm, q);
    let mut v = SVector::<f64, OMX_JOINTS>::from_column_slice(qdot);
    let prev = SVector::<f64, OMX_JOINTS>::from_column_slice(&state.last_sent);

    // 1. Acceleration: scale the change from the last command.
    let dv = v - prev;
    let mut s = 1.0f64;
    if let Some(a) = guards.max_accel {
        let n = (lin * dv).norm();
        if n > a * dt {
            s = s.min(a * dt / n);
        }
    }
    if let Some(a) = guards.max_angular_accel {
        let n = (ang * dv).norm();
        if n > a * dt {
            s = s.min(a * dt / n);
        }
    }
    if s < 1.0 {
        out.accel_limited = true;
        v = prev + dv * s;
    }

    // 2. Position constraints on the camera origin, as half-spaces
    //    a·p ≤ b: height above the plane, then the box faces.
    let p = arm.camera_pose(q).translation.vector;
    let n = Vector3::from(guards.table_normal);
    // Fixed-size: the control thread does not allocate.
    let mut halfspaces = [(Vector3::zeros(), 0.0, false); 7];
    halfspaces[0] = (-n, -(guards.table_offset + guards.min_height), false);
    let mut count = 1;
    if let Some([lo, hi]) = guards.workspace {
        for i in 0..3 {
            let mut e = Vector3::zeros();
            e[i] = 1.0;
            halfspaces[count] = (e, hi[i], true);
            halfspaces[count + 1] = (-e, -lo[i], true);
            count += 2;
        }
    }
    let halfspaces = &halfspaces[..count];
    // Project away the outward component of every constraint the next
    // step would violate (a few rounds: one projection can re-awaken
    // another); if some still would be crossed, hold.
    // Horizon two periods: a command written now acts until the one after
    // next takes over (the servos are read before they are written).
    let horizon = 2.0 * dt;
    let mut crossing = false;
    for _round in 0..4 {
        crossing = false;
        for (a, b, is_box) in halfspaces {
            let rate = (a.transpose() * lin * v)[0];
            let next = a.dot(&p) + rate * horizon;
            if next > *b && rate > 0.0 {
                let g = (a.transpose() * lin).transpose();
                let gg = g.norm_squared();
                if gg > 1e-12 {
                    v -= g * (rate / gg);
                } else {
                    v *= 0.0;
                }
                if *is_box {
                    out.workspace = true;
                } else {
                    out.filtered.min_height = true;
                }
                crossing = true;
            }
        }
        if !crossing {
            break;
        }
    }
    if crossing {
        v *= 0.0;
    }

    // 3. Joint limits: a joint that would cross into the margin moving
    //    outward. If a position guard already reshaped the command, stop
    //    rather than trade one rule for another (as `filter` does).
    for i in 0..OMX_JOINTS {
        let next = q[i] + v[i] * dt;
        let hi = limits.upper()[i] - limit_margin;
        let lo = limits.lower()[i] + limit_margin;
        if (v[i] > 0.0 && next > hi) || (v[i] < 0.0 && next < lo) {
            out.filtered.limit_hold = true;
        }
    }
    if out.filtered.limit_hold {
        if out.filtered.min_height || out.workspace {
            v *= 0.0;
        } else {
            for i in 0..OMX_JOINTS {
                let next = q[i] + v[i] * dt;
                let hi = limits.upper()[i] - limit_margin;
                let lo = limits.lower()[i] + limit_margin;
                if (v[i] > 0.0 && next > hi) || (v[i] < 0.0 && next < lo) {
                    v[i] = 0.0;
                }
            }
        }
    }

    // 4. Speeds: joint caps × speed scale, camera speed caps; scaling as a
    //    whole keeps the direction and every constraint above.
    let mut scale = 1.0f64;
    for i in 0..OMX_JOINTS {
        let m = limits.max_speed()[i] * guards.speed_scale;
        if v[i].abs() > m {
            scale = scale.min(m / v[i].abs());
        }
    }
    if scale < 1.0 {
        out.filtered.saturated = true;
    }
    let mut tscale = 1.0f64;
    if let Some(m) = guards.max_speed {
        let n = (lin * v).norm() * scale;
        if n > m {
            tscale = tscale.min(m / n);
        }
    }
    if let Some(m) = guards.max_rate {
        let n = (ang * v).norm() * scale;
        if n > m {
            tscale = tscale.min(m / n);
        }
    }
    if tscale < 1.0 {
        out.twist_limited = true;
    }
    v *= scale * tscale;
    out.filtered.qdot = std::array::from_fn(|i| v[i]);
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
