//! The two IBVS control laws, as pure functions.
//!
//! * **Task** (default): `q̇ = λ (L·J)⁺ e` — the joint velocities that best
//!   reduce the feature error in the least-squares sense of the image.
//! * **Paper** (arXiv 2409.13668, eq. for V then J⁻¹): `V = λ L⁺ e`, then
//!   `q̇ = J⁺ V`. With a 4-joint arm `J⁺V` only approximates V, so the two
//!   laws differ.
//!
//! `e = s* − s`; `L` is the feature interaction matrix, `J` the camera-frame
//! arm Jacobian. Joints in `held` are removed by zeroing their columns (see
//! [`super::pinv`]). The 4-joint forms are allocation-free; the `_dyn`
//! forms work for any joint and point count.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use super::IbvsError;
use super::pinv::{Damping, PinvInfo, damped_solve};

/// Joint velocities (and camera twist) produced by a law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawSolution {
    /// Joint velocities (rad/s).
    pub qdot: SVector<f64, 4>,
    /// Camera twist (v; ω) in camera axes: `J·q̇` for the task law, the
    /// commanded `λ L⁺ e` for the paper law.
    pub twist: SVector<f64, 6>,
    /// Condition number of the matrix inverted for q̇ (`L·J` or `J`); for
    /// the paper law the larger of that and `cond(L)`.
    pub info: PinvInfo,
}

fn zero_held(mut m: SMatrix<f64, 6, 4>, held: &[bool; 4]) -> (SMatrix<f64, 6, 4>, usize) {
    let mut n = 0;
    for (i, &h) in held.iter().enumerate() {
        if h {
            m.column_mut(i).fill(0.0);
            n += 1;
        }
    }
    (m, n)
}

/// Task law `q̇ = λ (L·J)⁺ e` with the held joints' columns removed.
pub fn task_law(
    l: &SMatrix<f64, 8, 6>,
    jc: &SMatrix<f64, 6, 4>,
    e: &SVector<f64, 8>,
    lambda: f64,
    held: &[bool; 4],
    damping: &Damping,
) -> Result<LawSolution, IbvsError> {
    let (jm, n_held) = zero_held(*jc, held);
    let a = l * jm;
    let (x, info) = damped_solve(a, e, n_held, damping)?;
    let qdot = exact_zero_held(x * lambda, held);
    Ok(LawSolution {
        qdot,
        twist: jc * qdot,
        info,
    })
}

/// First half of the paper law: the camera twist `V = λ L⁺ e`.
pub fn paper_twist(
    l: &SMatrix<f64, 8, 6>,
    e: &SVector<f64, 8>,
    lambda: f64,
    damping: &Damping,
) -> Result<(SVector<f64, 6>, PinvInfo), IbvsError> {
    let (v, info) = damped_solve(*l, e, 0, damping)?;
    Ok((v * lambda, info))
}

/// Second half of the paper law: `q̇ = J⁺ V` with held joints removed.
pub fn paper_joints(
    jc: &SMatrix<f64, 6, 4>,
    v: &SVector<f64, 6>,
    held: &[bool; 4],
    damping: &Damping,
) -> Result<(SVector<f64, 4>, PinvInfo), IbvsError> {
    let (jm, n_held) = zero_held(*jc, held);
    let (x, info) = damped_solve(jm, v, n_held, damping)?;
    Ok((exact_zero_held(x, held), info))
}

/// The SVD leaves round-off (~1e-17) in the held joints' entries; a held
/// joint must get exactly zero.
fn exact_zero_held(mut qdot: SVector<f64, 4>, held: &[bool; 4]) -> SVector<f64, 4> {
    for (i, &h) in held.iter().enumerate() {
        if h {
            qdot[i] = 0.0;
        }
    }
    qdot
}

/// Whole paper law for four joints.
pub fn paper_law(
    l: &SMatrix<f64, 8, 6>,
    jc: &SMatrix<f64, 6, 4>,
    e: &SVector<f64, 8>,
    lambda: f64,
    held: &[bool; 4],
    damping: &Damping,
) -> Result<LawSolution, IbvsError> {
    let (v, li) = paper_twist(l, e, lambda, damping)?;
    let (qdot, ji) = paper_joints(jc, &v, held, damping)?;
    Ok(LawSolution {
        qdot,
        twist: v,
        info: PinvInfo {
            cond: li.cond.max(ji.cond),
            damped: li.damped || ji.damped,
        },
    })
}

/// Task law for any number of joints and features (allocates).
pub fn task_law_dyn(
    l: &DMatrix<f64>,
    j: &DMatrix<f64>,
    e: &DVector<f64>,
    lambda: f64,
    damping: &Damping,
) -> Result<(DVector<f64>, PinvInfo), IbvsError> {
    if l.ncols() != j.nrows() || l.nrows() != e.len() {
        return Err(IbvsError::Length {
            what: "L·J vs e",
            expected: l.nrows(),
            got: e.len(),
        });
    }
    let (x, info) = damped_solve(l * j, e, 0, damping)?;
    Ok((x * lambda, info))
}

/// Free-flying camera law `V = λ L⁺ e` for any number of features (allocates).
pub fn twist_law_dyn(
    l: &DMatrix<f64>,
    e: &DVector<f64>,
    lambda: f64,
    damping: &Damping,
) -> Result<(DVector<f64>, PinvInfo), IbvsError> {
    if l.nrows() != e.len() {
        return Err(IbvsError::Length {
            what: "L vs e",
            expected: l.nrows(),
            got: e.len(),
        });
    }
    let (x, info) = damped_solve(l.clone(), e, 0, damping)?;
    Ok((x * lambda, info))
}
