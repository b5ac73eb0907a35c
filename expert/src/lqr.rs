//! Finite-horizon discrete LQR: the backward Riccati pass of a time-varying affine
//! system, and the path-tracking error model the expert linearises along its reference.
//!
//! The generic part ([`solve_finite_horizon`]) solves
//!
//! ```text
//!   min  sum_{k=0}^{N-1} (x_k' Q_k x_k + u_k' R_k u_k) + x_N' Q_f x_N
//!   s.t. x_{k+1} = A_k x_k + B_k u_k + c_k
//! ```
//!
//! exactly by dynamic programming: with the value function
//! `V_k(x) = x' P_k x + 2 p_k' x + const`, `P_N = Q_f`, `p_N = 0` and for `k = N-1 .. 0`
//!
//! ```text
//!   S_k = R_k + B_k' P_{k+1} B_k
//!   K_k = S_k^-1 B_k' P_{k+1} A_k            (feedback gain)
//!   d_k = S_k^-1 B_k' (P_{k+1} c_k + p_{k+1}) (feed-forward of the affine term)
//!   P_k = Q_k + A_k' P_{k+1} (A_k - B_k K_k)
//!   p_k = (A_k - B_k K_k)' (P_{k+1} c_k + p_{k+1})
//! ```
//!
//! and the optimal input is `u_k = -K_k x_k - d_k`. The affine term is what lets the
//! tracker see a curvature step coming: the reference steering angle jumps inside the
//! horizon and the optimal controller starts turning before it (preview control).
//!
//! The tracking model ([`TrackingModel`]) has the state
//! `x = [e_y, e_psi, e_delta, e_v]` (lateral error m, heading error rad, steering error
//! against the feed-forward `atan(L kappa)` rad, speed error in the gear's direction m/s)
//! and the input `u = [omega, a - a_ref]` (steering rate rad/s, acceleration deviation
//! m/s^2), linearised about the reference's curvature and signed speed at every step of
//! the horizon, so reversing (negative speed) needs no special case.

use nalgebra::{Cholesky, SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Errors of the Riccati pass.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LqrError {
    #[error("the horizon is empty")]
    EmptyHorizon,
    #[error("R + B'PB is not positive definite at step {step} (is R positive definite?)")]
    NotPositiveDefinite { step: usize },
    #[error("non-finite value in the Riccati pass at step {step}")]
    NonFinite { step: usize },
}

/// One step of a time-varying affine system with its stage cost.
#[derive(Clone, Debug, PartialEq)]
pub struct LqrStage<const N: usize, const M: usize> {
    pub a: SMatrix<f64, N, N>,
    pub b: SMatrix<f64, N, M>,
    /// Known additive term of the dynamics (reference changes inside the horizon).
    pub c: SVector<f64, N>,
    pub q: SMatrix<f64, N, N>,
    pub r: SMatrix<f64, M, M>,
}

/// The gains of one step: `u_k = -k x_k - d`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LqrGain<const N: usize, const M: usize> {
    pub k: SMatrix<f64, M, N>,
    pub d: SVector<f64, M>,
}

impl<const N: usize, const M: usize> LqrGain<N, M> {
    /// The optimal input at state `x`.
    pub fn input(&self, x: &SVector<f64, N>) -> SVector<f64, M> {
        -(self.k * x) - self.d
    }
}

/// The result of a backward pass: the gains of every step, and the value function at
/// step 0 (`V_0(x) = x' P_0 x + 2 p_0' x + const`).
#[derive(Clone, Debug, PartialEq)]
pub struct LqrSolution<const N: usize, const M: usize> {
    pub gains: Vec<LqrGain<N, M>>,
    pub p0: SMatrix<f64, N, N>,
    pub p0_linear: SVector<f64, N>,
}

/// Backward Riccati pass over `stages` (step 0 first) with terminal weight `qf`.
pub fn solve_finite_horizon<const N: usize, const M: usize>(
    stages: &[LqrStage<N, M>],
    qf: &SMatrix<f64, N, N>,
) -> Result<LqrSolution<N, M>, LqrError> {
    if stages.is_empty() {
        return Err(LqrError::EmptyHorizon);
    }
    let mut p = *qf;
    let mut pl = SVector::<f64, N>::zeros();
    let mut gains = vec![LqrGain { k: SMatrix::zeros(), d: SVector::zeros() }; stages.len()];
    for (step, st) in stages.iter().enumerate().rev() {
        let bt_p = st.b.transpose() * p;
        let s = st.r + bt_p * st.b;
        let chol = Cholesky::new(s).ok_or(LqrError::NotPositiveDefinite { step })?;
        let k = chol.solve(&(bt_p * st.a));
        let w = p * st.c + pl;
        let d = chol.solve(&(st.b.transpose() * w));
        let acl = st.a - st.b * k;
        let p_new = st.q + st.a.transpose() * p * acl;
        // Symmetrise: round-off would otherwise accumulate over long horizons.
        p = 0.5 * (p_new + p_new.transpose());
        pl = acl.transpose() * w;
        if !(p.iter().all(|v| v.is_finite()) && pl.iter().all(|v| v.is_finite())) {
            return Err(LqrError::NonFinite { step });
        }
        gains[step] = LqrGain { k, d };
    }
    Ok(LqrSolution { gains, p0: p, p0_linear: pl })
}

/// State dimension of the tracking model.
pub const TRACK_N: usize = 4;
/// Input dimension of the tracking model.
pub const TRACK_M: usize = 2;

/// Weights of the tracking LQR (diagonal `Q`, `R`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LqrWeights {
    /// Weight on the lateral error, 1/m^2.
    pub lateral: f64,
    /// Weight on the heading error, 1/rad^2.
    pub heading: f64,
    /// Weight on the steering error against the feed-forward, 1/rad^2.
    pub steer: f64,
    /// Weight on the speed error, s^2/m^2.
    pub speed: f64,
    /// Weight on the steering rate, s^2/rad^2.
    pub steer_rate: f64,
    /// Weight on the acceleration deviation from the profile, s^4/m^2.
    pub accel: f64,
    /// Terminal weight as a multiple of the stage weight.
    pub terminal_factor: f64,
}

impl Default for LqrWeights {
    fn default() -> Self {
        Self { lateral: 80.0, heading: 40.0, steer: 1.0, speed: 4.0, steer_rate: 0.4, accel: 1.0, terminal_factor: 4.0 }
    }
}

/// The reference at one step of the horizon.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HorizonPoint {
    /// Signed reference speed (negative when reversing), m/s.
    pub speed_mps: f64,
    /// Steering curvature `tan(delta) / L` of the reference, 1/m.
    pub curvature_1pm: f64,
    /// Reference steering angle `atan(L kappa)` (the feed-forward), rad.
    pub steer_rad: f64,
}

/// The linearised error model of a kinematic bicycle (rear axle) about a reference.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackingModel {
    pub wheelbase_m: f64,
    pub dt_s: f64,
    pub weights: LqrWeights,
}

impl TrackingModel {
    /// The stage from reference point `k` to `k + 1`.
    ///
    /// Continuous model (signed speed `v`, steering curvature `kappa`, feed-forward
    /// `delta_r = atan(L kappa)`, `g = (1 + tan^2 delta_r) / L`):
    /// `de_y = v e_psi`, `de_psi = v g e_delta - v kappa^2 e_y`, `de_delta = omega`,
    /// `de_v = a - a_ref`. Discretised by a third-order series of the matrix exponential
    /// (exact for `kappa = 0`); the reference's steering and speed changes between the two
    /// points enter as the affine term.
    pub fn stage(&self, now: &HorizonPoint, next: &HorizonPoint) -> LqrStage<TRACK_N, TRACK_M> {
        let dt = self.dt_s;
        let v = now.speed_mps;
        let tan_d = now.steer_rad.tan();
        let g = (1.0 + tan_d * tan_d) / self.wheelbase_m;
        let k2 = now.curvature_1pm * now.curvature_1pm;
        let mut ac = SMatrix::<f64, TRACK_N, TRACK_N>::zeros();
        ac[(0, 1)] = v;
        ac[(1, 0)] = -v * k2;
        ac[(1, 2)] = v * g;
        let mut bc = SMatrix::<f64, TRACK_N, TRACK_M>::zeros();
        bc[(2, 0)] = 1.0;
        bc[(3, 1)] = 1.0;
        let i = SMatrix::<f64, TRACK_N, TRACK_N>::identity();
        let a1 = ac * dt;
        let a2 = a1 * a1;
        let a3 = a2 * a1;
        let a = i + a1 + a2 * 0.5 + a3 * (1.0 / 6.0);
        let b = (i * dt + a1 * (dt / 2.0) + a2 * (dt / 6.0)) * bc;
        let c = SVector::<f64, TRACK_N>::new(0.0, 0.0, now.steer_rad - next.steer_rad, 0.0);
        let w = &self.weights;
        LqrStage {
            a,
            b,
            c,
            q: SMatrix::from_diagonal(&SVector::<f64, TRACK_N>::new(w.lateral, w.heading, w.steer, w.speed)),
            r: SMatrix::from_diagonal(&SVector::<f64, TRACK_M>::new(w.steer_rate, w.accel)),
        }
    }

    /// Terminal weight.
    pub fn terminal(&self) -> SMatrix<f64, TRACK_N, TRACK_N> {
        let w = &self.weights;
        SMatrix::from_diagonal(&SVector::<f64, TRACK_N>::new(w.lateral, w.heading, w.steer, w.speed))
            * w.terminal_factor
    }

    /// Solves the horizon given by `refs` (`refs.len() - 1` steps) and returns the first
    /// input `[omega, a - a_ref]` for the error state `x0`.
    pub fn first_input(
        &self,
        refs: &[HorizonPoint],
        x0: &SVector<f64, TRACK_N>,
    ) -> Result<SVector<f64, TRACK_M>, LqrError> {
        if refs.len() < 2 {
            return Err(LqrError::EmptyHorizon);
        }
        let stages: Vec<_> = refs.windows(2).map(|w| self.stage(&w[0], &w[1])).collect();
        let sol = solve_finite_horizon(&stages, &self.terminal())?;
        Ok(sol.gains[0].input(x0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn scalar_stage(a: f64, b: f64, c: f64, q: f64, r: f64) -> LqrStage<1, 1> {
        LqrStage {
            a: SMatrix::from_element(a),
            b: SMatrix::from_element(b),
            c: SVector::<f64, 1>::new(c),
            q: SMatrix::from_element(q),
            r: SMatrix::from_element(r),
        }
    }

    #[test]
    fn scalar_one_and_two_steps_by_hand() {
        // x' = x + u, q = r = qf = 1.
        // N = 1: K0 = qf/(r+qf) = 1/2, P0 = q + qf r/(r+qf) = 3/2.
        let st = scalar_stage(1.0, 1.0, 0.0, 1.0, 1.0);
        let qf = SMatrix::<f64, 1, 1>::from_element(1.0);
        let s1 = solve_finite_horizon(std::slice::from_ref(&st), &qf).expect("solve");
        assert!((s1.gains[0].k[(0, 0)] - 0.5).abs() < 1e-15);
        assert!((s1.p0[(0, 0)] - 1.5).abs() < 1e-15);
        // N = 2: K1 = 1/2, P1 = 3/2; K0 = P1/(1+P1) = 3/5, P0 = 1 + P1 - P1 K0 = 8/5.
        let s2 = solve_finite_horizon(&[st.clone(), st], &qf).expect("solve");
        assert!((s2.gains[1].k[(0, 0)] - 0.5).abs() < 1e-15);
        assert!((s2.gains[0].k[(0, 0)] - 0.6).abs() < 1e-15);
        assert!((s2.p0[(0, 0)] - 1.6).abs() < 1e-15);
        // Affine, N = 1: x1 = x0 + u + 1, min u^2 + x1^2 -> u = -(x0 + 1)/2.
        let sa = solve_finite_horizon(&[scalar_stage(1.0, 1.0, 1.0, 1.0, 1.0)], &qf).expect("solve");
        for x0 in [-2.0, 0.0, 0.7] {
            let u = sa.gains[0].input(&SVector::<f64, 1>::new(x0))[0];
            assert!((u + 0.5 * (x0 + 1.0)).abs() < 1e-15, "x0 {x0}: u {u}");
        }
    }

    /// The finite-horizon problem solved as one least-squares problem over the stacked
    /// inputs: returns the optimal input sequence and the optimal cost.
    fn dense_solution<const N: usize, const M: usize>(
        stages: &[LqrStage<N, M>],
        qf: &SMatrix<f64, N, N>,
        x0: &SVector<f64, N>,
    ) -> (Vec<SVector<f64, M>>, f64) {
        let h = stages.len();
        // x_k = F_k x0 + G_k U + e_k, with U = [u_0; ...; u_{h-1}].
        let mut f = DMatrix::<f64>::identity(N, N);
        let mut g = DMatrix::<f64>::zeros(N, M * h);
        let mut e = DVector::<f64>::zeros(N);
        let mut xs = vec![(f.clone(), g.clone(), e.clone())];
        for (k, st) in stages.iter().enumerate() {
            let a = DMatrix::from_column_slice(N, N, st.a.as_slice());
            let b = DMatrix::from_column_slice(N, M, st.b.as_slice());
            let c = DVector::from_column_slice(st.c.as_slice());
            f = &a * &f;
            g = &a * &g;
            g.view_mut((0, M * k), (N, M)).copy_from(&b);
            e = &a * &e + c;
            xs.push((f.clone(), g.clone(), e.clone()));
        }
        // Cost = sum_k |W_k (F_k x0 + G_k U + e_k)|^2 + sum_k u_k' R_k u_k  -> normal equations.
        let x0d = DVector::from_column_slice(x0.as_slice());
        let mut hess = DMatrix::<f64>::zeros(M * h, M * h);
        let mut grad = DVector::<f64>::zeros(M * h);
        for (k, (fk, gk, ek)) in xs.iter().enumerate() {
            let w = if k < h { stages[k].q } else { *qf };
            let w = DMatrix::from_column_slice(N, N, w.as_slice());
            let off = fk * &x0d + ek;
            hess += gk.transpose() * &w * gk;
            grad += gk.transpose() * &w * off;
            if k < h {
                let r = DMatrix::from_column_slice(M, M, stages[k].r.as_slice());
                let mut blk = hess.view_mut((M * k, M * k), (M, M));
                blk += r;
            }
        }
        let u = hess.clone().cholesky().expect("positive definite").solve(&(-&grad));
        let mut cost = 0.0;
        for (k, (fk, gk, ek)) in xs.iter().enumerate() {
            let x = fk * &x0d + gk * &u + ek;
            let w = if k < h { stages[k].q } else { *qf };
            let w = DMatrix::from_column_slice(N, N, w.as_slice());
            cost += (x.transpose() * &w * &x)[(0, 0)];
            if k < h {
                let r = DMatrix::from_column_slice(M, M, stages[k].r.as_slice());
                let uk = u.rows(M * k, M).into_owned();
                cost += (uk.transpose() * r * &uk)[(0, 0)];
            }
        }
        let seq = (0..h).map(|k| SVector::<f64, M>::from_column_slice(u.rows(M * k, M).as_slice())).collect();
        (seq, cost)
    }

    #[test]
    fn riccati_matches_dense_least_squares_time_varying_affine() {
        // A 2-state double integrator with time-varying gain and drift, 2 inputs, 15 steps.
        let h = 15;
        let stages: Vec<LqrStage<2, 2>> = (0..h)
            .map(|k| {
                let t = k as f64;
                LqrStage {
                    a: SMatrix::<f64, 2, 2>::new(1.0, 0.1 * (1.0 + 0.05 * t), -0.02 * t.sin(), 1.0),
                    b: SMatrix::<f64, 2, 2>::new(0.005, 0.0, 0.1, 0.03 * t.cos()),
                    c: SVector::<f64, 2>::new(0.01 * t.cos(), -0.02 + 0.003 * t),
                    q: SMatrix::<f64, 2, 2>::new(2.0 + 0.1 * t, 0.3, 0.3, 1.0),
                    r: SMatrix::<f64, 2, 2>::new(0.5, 0.1, 0.1, 0.8 + 0.01 * t),
                }
            })
            .collect();
        let qf = SMatrix::<f64, 2, 2>::new(10.0, 1.0, 1.0, 5.0);
        let sol = solve_finite_horizon(&stages, &qf).expect("solve");
        for x0 in [SVector::<f64, 2>::new(1.0, -0.5), SVector::<f64, 2>::new(-0.3, 2.0)] {
            let (u_dense, cost_dense) = dense_solution(&stages, &qf, &x0);
            // Roll the Riccati policy out and compare inputs along the way.
            let mut x = x0;
            for (k, st) in stages.iter().enumerate() {
                let u = sol.gains[k].input(&x);
                assert!((u - u_dense[k]).amax() < 1e-9, "step {k}: {u} vs {}", u_dense[k]);
                x = st.a * x + st.b * u + st.c;
            }
            // The value function at step 0 equals the optimal cost up to the constant term,
            // which we get from x0 = 0.
            let (_, cost_zero) = dense_solution(&stages, &qf, &SVector::zeros());
            let v = (x0.transpose() * sol.p0 * x0)[(0, 0)] + 2.0 * sol.p0_linear.dot(&x0);
            assert!((v + cost_zero - cost_dense).abs() < 1e-9, "{v} + {cost_zero} vs {cost_dense}");
        }
    }

    #[test]
    fn tracking_model_matches_dense_and_reverse_is_stable() {
        let model = TrackingModel { wheelbase_m: 2.875, dt_s: 0.1, weights: LqrWeights::default() };
        for sign in [1.0, -1.0] {
            // A curvature step inside the horizon.
            let refs: Vec<HorizonPoint> = (0..16)
                .map(|k| {
                    let kappa = if k < 8 { 0.0 } else { 0.2 };
                    HorizonPoint { speed_mps: sign * 1.5, curvature_1pm: kappa, steer_rad: (2.875 * kappa).atan() }
                })
                .collect();
            let stages: Vec<_> = refs.windows(2).map(|w| model.stage(&w[0], &w[1])).collect();
            let sol = solve_finite_horizon(&stages, &model.terminal()).expect("solve");
            let x0 = SVector::<f64, 4>::new(0.3, -0.1, 0.05, -0.2);
            let (u_dense, _) = dense_solution(&stages, &model.terminal(), &x0);
            assert!((sol.gains[0].input(&x0) - u_dense[0]).amax() < 1e-9);
            // Closed loop on the linear model with a long receding horizon converges.
            let mut x = x0;
            let straight: Vec<HorizonPoint> =
                refs.iter().map(|r| HorizonPoint { curvature_1pm: 0.0, steer_rad: 0.0, ..*r }).collect();
            for _ in 0..100 {
                let u = model.first_input(&straight, &x).expect("solve");
                x = model.stage(&straight[0], &straight[1]).a * x + model.stage(&straight[0], &straight[1]).b * u;
            }
            assert!(x.amax() < 1e-3, "sign {sign}: {x}");
            // The preview turns the wheels toward the coming left turn before it starts: on
            // the optimal trajectory from zero error the wheels are well over by step 8.
            let mut x = SVector::<f64, 4>::zeros();
            for (k, st) in stages.iter().enumerate().take(8) {
                let u = sol.gains[k].input(&x);
                x = st.a * x + st.b * u + st.c;
            }
            let steer_at_step = x[2] + refs[8].steer_rad;
            assert!(steer_at_step > 0.3 * refs[8].steer_rad, "sign {sign}: steering {steer_at_step} at the step");
        }
    }

    #[test]
    fn singular_input_weight_is_an_error() {
        let st = LqrStage::<1, 1> {
            a: SMatrix::from_element(1.0),
            b: SMatrix::from_element(0.0),
            c: SVector::zeros(),
            q: SMatrix::from_element(1.0),
            r: SMatrix::from_element(0.0),
        };
        assert_eq!(
            solve_finite_horizon(&[st], &SMatrix::from_element(1.0)),
            Err(LqrError::NotPositiveDefinite { step: 0 })
        );
        assert_eq!(solve_finite_horizon::<1, 1>(&[], &SMatrix::from_element(1.0)), Err(LqrError::EmptyHorizon));
    }
}
