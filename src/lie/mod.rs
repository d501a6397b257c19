//! Matrix Lie groups used by the estimators: [`so3`] (rotations, as unit quaternions) and [`se3`] (rigid motions,
//! as isometries).
//!
//! Both modules have the same shape: `hat`/`vee`, `exp`/`log`, `adjoint`, `left_jacobian`, `left_jacobian_inv`,
//! `right_jacobian`, `right_jacobian_inv`. The perturbation conventions are those of the crate root: the left
//! Jacobian `J_l(a)` satisfies `Exp(a + δ) ≈ Exp(J_l(a)·δ)·Exp(a)` and the right Jacobian
//! `Exp(a + δ) ≈ Exp(a)·Exp(J_r(a)·δ)`, both to first order in δ (\[Kang18\] Sec. 4.2.1, \[Sola18\] Eqs. (143)–(146)).

pub mod se3;
pub mod so3;
