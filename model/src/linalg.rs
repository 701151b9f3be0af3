//! Bounded numeric kernels. nalgebra's `svd` iterates until it converges, with no cap, and on
//! extreme but finite input (entries near 1e-308 or 1e308) it never does: a staged reference
//! hung the daemon's realtime thread inside it. [`svd`] refuses non-finite and empty input and
//! stops after [`MAX_SVD_ITERATIONS`]; every SVD in vservo goes through it.

use nalgebra::allocator::Allocator;
use nalgebra::{
    DMatrix, DefaultAllocator, Dim, DimDiff, DimMin, DimMinimum, DimSub, Matrix3, OMatrix,
    Rotation3, Vector3, SVD, U1,
};

/// Iteration cap of [`svd`]. The matrices of vservo (at most 16 x 9) converge in well under 100.
pub const MAX_SVD_ITERATIONS: usize = 10_000;

/// Why [`svd`] refused or failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SvdError {
    #[error("the matrix is empty")]
    Empty,
    #[error("the matrix has a non-finite entry")]
    NonFinite,
    #[error("the SVD did not converge in {MAX_SVD_ITERATIONS} iterations")]
    NoConvergence,
}

/// The SVD of `m` (singular values sorted, descending), with finite input and an iteration cap.
///
/// # Errors
/// [`SvdError`]: an empty or non-finite `m`, or no convergence within [`MAX_SVD_ITERATIONS`].
pub fn svd<R: DimMin<C>, C: Dim>(
    m: OMatrix<f64, R, C>,
    compute_u: bool,
    compute_v: bool,
) -> Result<SVD<f64, R, C>, SvdError>
where
    DimMinimum<R, C>: DimSub<U1>,
    DefaultAllocator: Allocator<R, C>
        + Allocator<C>
        + Allocator<R>
        + Allocator<DimDiff<DimMinimum<R, C>, U1>>
        + Allocator<DimMinimum<R, C>, C>
        + Allocator<R, DimMinimum<R, C>>
        + Allocator<DimMinimum<R, C>>,
{
    if m.is_empty() {
        return Err(SvdError::Empty);
    }
    if !m.iter().all(|v| v.is_finite()) {
        return Err(SvdError::NonFinite);
    }
    let out = SVD::try_new(m, compute_u, compute_v, f64::EPSILON, MAX_SVD_ITERATIONS)
        .ok_or(SvdError::NoConvergence)?;
    if out.singular_values.iter().all(|s| s.is_finite()) {
        Ok(out)
    } else {
        Err(SvdError::NonFinite)
    }
}

/// The rotation nearest `m` in the Frobenius norm (orthogonal Procrustes: `U diag(1, 1, det) V^T`
/// of the SVD `m = U S V^T`). `None` when the SVD fails ([`svd`]).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let svd = svd(*m, true, true).ok()?;
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt;
    Some(Rotation3::from_matrix_unchecked(r))
}

/// A `rows x cols` matrix of NaN: what a pseudo-inverse returns when its SVD fails, so that the
/// caller's finite-output check (the controller's `Fault::Numerical`) stops the command.
pub fn nan_matrix(rows: usize, cols: usize) -> DMatrix<f64> {
    DMatrix::from_element(rows, cols, f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, Matrix3};

    #[test]
    fn extreme_and_non_finite_input_is_refused_or_bounded_never_a_hang() {
        let m = Matrix3::new(1e-308, 1e308, 0.0, 0.0, 1e-308, 1e308, 1e308, 0.0, 1e-308);
        // finite but extreme: either a finite answer or a refusal, and it returns
        let _ = svd(m, true, true);
        let mut n = DMatrix::<f64>::identity(8, 6);
        n[(0, 0)] = f64::NAN;
        assert_eq!(svd(n, true, true).err(), Some(SvdError::NonFinite));
        assert_eq!(
            svd(DMatrix::<f64>::zeros(0, 3), true, true).err(),
            Some(SvdError::Empty)
        );
        let ok = svd(
            Matrix3::new(2.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 1.0),
            true,
            true,
        )
        .expect("a plain matrix");
        assert_eq!(ok.singular_values[0], 3.0);
    }
}
