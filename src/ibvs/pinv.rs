//! SVD pseudo-inverse with singular-value damping near singularities.
//!
//! Well-conditioned systems get the plain Moore–Penrose solution (so the
//! reference vectors match to round-off). Singular values below
//! `σmax / max_condition` are damped, `σ / (σ² + μ²)` with
//! `μ² = (1 − (σ/ε)²)·ε²`, which is continuous at the threshold ε and goes
//! to zero at σ = 0 instead of blowing up (the arm slows down near a
//! singularity instead of lurching).
//!
//! Joints held at a limit are removed by zeroing their columns: the
//! pseudo-inverse of `[A 0]` is `[A⁺; 0]`, so the solution equals the one
//! of the reduced system, without changing matrix sizes (no allocation).
//! Those `structural_zeros` singular values are excluded from the
//! condition number.

use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, DimDiff, DimMin, DimMinimum, DimSub, OMatrix, OVector, U1};

use super::IbvsError;

/// Damping policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    /// Condition number above which the smallest singular values are damped.
    pub max_condition: f64,
}

impl Default for Damping {
    fn default() -> Self {
        Self { max_condition: 1e4 }
    }
}

/// What the solve found out about the matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinvInfo {
    /// σmax / σmin over the non-structural singular values (∞ if rank-deficient).
    pub cond: f64,
    /// True when at least one singular value was damped.
    pub damped: bool,
}

/// Singular values at or below this fraction of σmax count as exact zeros.
const ZERO_REL: f64 = 1e-12;

/// `x = A⁺ b` with damping; `structural_zeros` is how many columns of `a`
/// were deliberately zeroed. Works for fixed (allocation-free) and dynamic
/// sizes.
pub fn damped_solve<R, C>(
    a: OMatrix<f64, R, C>,
    b: &OVector<f64, R>,
    structural_zeros: usize,
    damping: &Damping,
) -> Result<(OVector<f64, C>, PinvInfo), IbvsError>
where
    R: DimMin<C>,
    C: Dim,
    DimMinimum<R, C>: DimSub<U1>,
    DefaultAllocator: Allocator<R, C>
        + Allocator<C>
        + Allocator<R>
        + Allocator<DimDiff<DimMinimum<R, C>, U1>>
        + Allocator<DimMinimum<R, C>, C>
        + Allocator<R, DimMinimum<R, C>>
        + Allocator<DimMinimum<R, C>>,
{
    if !a.iter().all(|x| x.is_finite()) || !b.iter().all(|x| x.is_finite()) {
        return Err(IbvsError::NonFinite {
            what: "pseudo-inverse input",
            index: 0,
            value: f64::NAN,
        });
    }
    let (_, ncols) = a.shape_generic();
    let svd = nalgebra::SVD::try_new_unordered(a, true, true, f64::EPSILON * 5.0, 1000)
        .ok_or(IbvsError::SvdFailed)?;
    let (Some(u), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(IbvsError::SvdFailed);
    };
    let sv = &svd.singular_values;
    let smax = sv.iter().copied().fold(0.0f64, f64::max);
    let mut x = OVector::<f64, C>::zeros_generic(ncols, U1);
    if smax <= 0.0 {
        return Ok((
            x,
            PinvInfo {
                cond: f64::INFINITY,
                damped: false,
            },
        ));
    }
    let zero = smax * ZERO_REL;
    let eps = smax / damping.max_condition;
    let mut zeros = 0usize;
    let mut smin = f64::INFINITY;
    let mut damped = false;
    for (i, &s) in sv.iter().enumerate() {
        let inv = if s <= zero {
            zeros += 1;
            0.0
        } else {
            smin = smin.min(s);
            if s < eps {
                damped = true;
                let mu2 = (1.0 - (s / eps).powi(2)) * eps * eps;
                s / (s * s + mu2)
            } else {
                1.0 / s
            }
        };
        if inv != 0.0 {
            // x += v_i · inv · (u_iᵀ b)
            let coef = inv * u.column(i).dot(b);
            x.axpy(coef, &v_t.row(i).transpose(), 1.0);
        }
    }
    let cond = if zeros > structural_zeros {
        f64::INFINITY
    } else {
        smax / smin
    };
    Ok((x, PinvInfo { cond, damped }))
}
