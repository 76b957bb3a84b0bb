//! The iteration a step runs (`solver.method`): our semi-implicit substitution, the baselines
//! of issue #4, and their accelerations. Every method solves the same implicit Euler step,
//! `min_y G(y) = Σ ½ m_i ‖y_i − ỹ_i‖² + h² E(y)` with the same force `−∂E/∂y` and the same
//! 3×3 blocks `D_i = m_i I + h² Σ_j A_ij` (kernels::gradient_and_diagonal_split); they differ
//! only in how an iterate is updated:
//!
//! | method | update of `yᵏ` |
//! | --- | --- |
//! | `ppd` (default) | block Jacobi `Δ = D⁻¹ r`, per-vertex step length (Eq. 24–25, 30–32) |
//! | `ppd-chebyshev` | the same, then Chebyshev semi-iteration (Wang 2015) |
//! | `ppd-anderson` | the same map, Anderson-accelerated (Peng et al. 2018) |
//! | `descent` | Wang & Yang 2016: `Δ = α P⁻¹ r` with their Jacobi preconditioner `P = diag(M + h² H)`, the diagonal of the exact Hessian at the iterate (`assembly::HessianDiagonal`; an entry below the mass raised to it), and their step length adjustment |
//! | `descent-chebyshev` | the same, then Chebyshev semi-iteration (their full method) |
//! | `newton` | one inexact Newton step: preconditioned CG on `∇²G p = −∇G` with finite-difference Hessian products, Armijo backtracking (`solver::newton`) |
//!
//! **Chebyshev** (Wang 2015, Wang & Yang 2016 §5): with `ŷᵏ⁺¹` the plain update of `yᵏ`,
//! `yᵏ⁺¹ = ω_{k+1} (ŷᵏ⁺¹ − yᵏ⁻¹) + yᵏ⁻¹`, `ω = 1` for the first `chebyshev_delay` iterations,
//! then `ω = 2/(2 − ρ²)`, then `ω ← 4/(4 − ρ² ω)`; ρ (`chebyshev_rho`) estimates the spectral
//! radius of the plain iteration.
//!
//! **Energy checks.** Every [`CHECK_INTERVAL`] iterations the descent and Chebyshev methods
//! evaluate `G` (a global sum: the one reduction these methods need). If it rose since the last
//! check, the iterate goes back to that checkpoint and the Chebyshev sequence restarts; `descent`
//! also multiplies its step `α` by 0.7 (Wang & Yang's step length adjustment; α is kept across
//! steps, so later steps reuse it), `ppd-chebyshev` multiplies ρ by 0.9 instead (our step
//! length needs no α). Otherwise the iterate becomes the new checkpoint.
//!
//! **Anderson** (type II, window m = `anderson_window`): with `g = 𝒢(yᵏ)` the plain update and
//! `f = g − yᵏ`, `yᵏ⁺¹ = g − ΔG θ` where θ minimises `‖f − ΔF θ‖` over the last m differences
//! of `f` and `g` (normal equations, Tikhonov-regularised). Safeguard (Peng et al.): an
//! accelerated iterate whose `G` exceeds the previous iterate's is replaced by the plain update
//! of the previous iterate, and the history is cleared.

use crate::math::{Real, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Iterations between the energy checks of the descent and Chebyshev methods.
pub const CHECK_INTERVAL: usize = 8;

/// Which iteration the solver runs (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SolverMethod {
    /// Semi-implicit successive substitution with per-vertex step length (the paper).
    #[default]
    Ppd,
    /// [`SolverMethod::Ppd`] with Chebyshev semi-iterative acceleration.
    PpdChebyshev,
    /// [`SolverMethod::Ppd`] with Anderson acceleration.
    PpdAnderson,
    /// Wang & Yang 2016: Jacobi-preconditioned gradient descent, adaptive step length.
    Descent,
    /// [`SolverMethod::Descent`] with Chebyshev acceleration (Wang & Yang's method).
    DescentChebyshev,
    /// Projected Newton: Gauss–Newton Hessian, PCG, Armijo (`solver::projected_newton`).
    NewtonPcg,
    /// Inexact Newton (the reference solution `y*`).
    Newton,
}

/// The preconditioner of `newton-pcg`'s CG (`solver.preconditioner`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preconditioner {
    /// The paper's 3×3 blocks `D_i` (Eq. 43), inverted: one multiply per vertex.
    #[default]
    BlockJacobi,
    /// One V-cycle of aggregation multigrid on the assembled system (`solver::multigrid`).
    Multigrid,
    /// Block Jacobi, and multigrid for the rest of a step once a linear solve of it needs more
    /// than 10 CG iterations (cheap systems never pay for the assembly).
    Auto,
    /// A sparse Cholesky factor of the assembled system (`solver::cholesky`), factorized where
    /// multigrid would set up its cycle.
    Cholesky,
}

impl Preconditioner {
    /// The name used in scene files.
    pub fn name(self) -> &'static str {
        match self {
            Preconditioner::BlockJacobi => "block-jacobi",
            Preconditioner::Multigrid => "multigrid",
            Preconditioner::Auto => "auto",
            Preconditioner::Cholesky => "cholesky",
        }
    }
}

/// The time integrator (`solver.integrator`): what the step's incremental potential
/// `G(y) = ½ ‖y − ỹ‖²_M + ĥ² E(y)` and the velocity update are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Backward Euler (the paper's): `ĥ = h`, `ỹ = x + h v + h² a_ext`, `v' = (y − x)/h`.
    /// First order; its numerical damping grows with h.
    #[default]
    ImplicitEuler,
    /// BDF2 (`newton-pcg` only): `ĥ = 2h/3`, `ỹ = (4x − x₋)/3 + ĥ (4v − v₋)/3 + ĥ² a_ext`,
    /// `v' = (3y − 4x + x₋)/(2h)` with `(x₋, v₋)` the last step's start. Second order: exact
    /// for a free fall, far less damping at a given h. Its first step (no last step) takes
    /// the history of a motion under the external forces alone, `x₋ = x − h v + h² a_ext/2`,
    /// `v₋ = v − h a_ext`, i.e. `ỹ = x + h v + h² a_ext/2` (`x₋ = x − h v`, `v₋ = v` left a
    /// free fall `h g/2` slow for good, implicit Euler's lag).
    Bdf2,
}

impl Integrator {
    /// The name used in scene files.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::ImplicitEuler => "implicit-euler",
            Integrator::Bdf2 => "bdf2",
        }
    }

    /// `ĥ`, the step that scales the potential's energies (`ĥ²`) for a time step `h`.
    pub fn potential_step(self, h: Real) -> Real {
        match self {
            Integrator::ImplicitEuler => h,
            Integrator::Bdf2 => 2.0 * h / 3.0,
        }
    }
}

impl SolverMethod {
    /// Every method, in the order the reports list them.
    pub const ALL: [SolverMethod; 7] = [
        SolverMethod::Ppd,
        SolverMethod::PpdChebyshev,
        SolverMethod::PpdAnderson,
        SolverMethod::Descent,
        SolverMethod::DescentChebyshev,
        SolverMethod::NewtonPcg,
        SolverMethod::Newton,
    ];

    /// The name used in scene files and `--set solver.method=…`.
    pub fn name(self) -> &'static str {
        match self {
            SolverMethod::Ppd => "ppd",
            SolverMethod::PpdChebyshev => "ppd-chebyshev",
            SolverMethod::PpdAnderson => "ppd-anderson",
            SolverMethod::Descent => "descent",
            SolverMethod::DescentChebyshev => "descent-chebyshev",
            SolverMethod::NewtonPcg => "newton-pcg",
            SolverMethod::Newton => "newton",
        }
    }

    /// Chebyshev semi-iteration on top of the plain update.
    pub fn chebyshev(self) -> bool {
        matches!(
            self,
            SolverMethod::PpdChebyshev | SolverMethod::DescentChebyshev
        )
    }

    /// Wang & Yang's preconditioned gradient descent.
    pub fn descent(self) -> bool {
        matches!(self, SolverMethod::Descent | SolverMethod::DescentChebyshev)
    }

    /// Whether the method keeps rigid obstacles by a barrier with friction in its potential
    /// (`solver::obstacle_barrier`) rather than by projection and a friction pass.
    pub fn has_obstacle_barrier(self) -> bool {
        self == SolverMethod::NewtonPcg
    }

    /// Whether the method has self-contact and the friction between membranes in its potential
    /// (`solver::self_contact::newton`) rather than in the paper's local step and a friction
    /// pass.
    pub fn has_contact_potential(self) -> bool {
        self == SolverMethod::NewtonPcg
    }

    /// Whether the method checks the energy every [`CHECK_INTERVAL`] iterations.
    pub fn checks_energy(self) -> bool {
        self.chebyshev() || self.descent()
    }
}

impl std::fmt::Display for SolverMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for SolverMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        SolverMethod::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                let names: Vec<_> = SolverMethod::ALL.iter().map(|m| m.name()).collect();
                format!(
                    "unknown solver.method {s:?}: expected one of {}",
                    names.join(", ")
                )
            })
    }
}

/// The per-step state of the accelerations and the energy checks.
#[derive(Default)]
pub(crate) struct Acceleration {
    /// Iterations since the Chebyshev sequence (re)started.
    pub chebyshev_count: usize,
    /// The current ω.
    pub omega: Real,
    /// ρ in use (`chebyshev_rho`, reduced by rollbacks of `ppd-chebyshev`).
    pub rho: Real,
    /// Chebyshev: `yᵏ⁻¹`; Anderson: the iterate the iteration started at (before its
    /// safeguard), for the move it reports.
    pub older: Vec<Vec3>,
    /// `yᵏ`, copied before the update.
    pub before: Vec<Vec3>,
    /// The last accepted checkpoint and its `G`.
    pub checkpoint: Vec<Vec3>,
    pub checkpoint_potential: Real,
    /// Wang & Yang's step length α (kept across steps; 0: not yet set).
    pub alpha: Real,
    /// Anderson: the last plain update `g`, its `f = g − y`, and the differences.
    pub last_g: Vec<Vec3>,
    pub last_f: Vec<Vec3>,
    pub has_last: bool,
    pub history_g: VecDeque<Vec<Vec3>>,
    pub history_f: VecDeque<Vec<Vec3>>,
    /// Anderson: `G` of the previous iterate, and whether the current one was extrapolated.
    pub last_potential: Real,
    pub extrapolated: bool,
    /// Energy-check rollbacks in this step (diagnostics).
    pub rollbacks: usize,
    /// Iterations since the last energy check.
    pub since_check: usize,
    /// Anderson's output buffer, and a spare buffer for `f`.
    pub scratch: Vec<Vec3>,
    pub scratch_f: Vec<Vec3>,
    /// Newton: `‖∇G‖` at the step's first iteration (the forcing term's scale; 0: not yet).
    pub newton_initial_gradient: Real,
}

impl Acceleration {
    /// Resets the per-step state at `y⁰` with potential `g0`.
    pub fn begin_step(&mut self, y0: &[Vec3], g0: Real, rho: Real) {
        self.chebyshev_count = 0;
        self.omega = 1.0;
        self.rho = rho;
        self.rollbacks = 0;
        self.since_check = 0;
        copy_into(&mut self.checkpoint, y0);
        self.older.clear();
        self.checkpoint_potential = g0;
        self.has_last = false;
        self.history_g.clear();
        self.history_f.clear();
        self.last_potential = g0;
        self.extrapolated = false;
    }

    /// The next Chebyshev weight (module docs).
    pub fn next_omega(&mut self, delay: usize) -> Real {
        let k = self.chebyshev_count;
        self.chebyshev_count += 1;
        let rho2 = self.rho * self.rho;
        self.omega = if k < delay {
            1.0
        } else if k == delay {
            2.0 / (2.0 - rho2)
        } else {
            4.0 / (4.0 - rho2 * self.omega)
        };
        self.omega
    }

    /// Anderson: records `g` (the plain update of `y`) and returns the extrapolated iterate
    /// written into `out`; false when there is no history yet (then `out = g`).
    pub fn anderson(&mut self, y: &[Vec3], g: &[Vec3], window: usize, out: &mut Vec<Vec3>) -> bool {
        // f = g − y, and the differences in the oldest buffers once the window is full (no
        // allocation from then on)
        let mut f = std::mem::take(&mut self.scratch_f);
        f.clear();
        f.par_extend(g.par_iter().zip(y.par_iter()).map(|(g, y)| *g - *y));
        if self.has_last {
            let (mut dg, mut df) = if self.history_g.len() >= window {
                (
                    self.history_g.pop_front().unwrap_or_default(),
                    self.history_f.pop_front().unwrap_or_default(),
                )
            } else {
                (Vec::new(), Vec::new())
            };
            dg.clear();
            dg.par_extend(
                g.par_iter()
                    .zip(self.last_g.par_iter())
                    .map(|(a, b)| *a - *b),
            );
            df.clear();
            df.par_extend(
                f.par_iter()
                    .zip(self.last_f.par_iter())
                    .map(|(a, b)| *a - *b),
            );
            self.history_g.push_back(dg);
            self.history_f.push_back(df);
            while self.history_g.len() > window {
                self.history_g.pop_front();
                self.history_f.pop_front();
            }
        }
        copy_into(&mut self.last_g, g);
        self.scratch_f = std::mem::replace(&mut self.last_f, f);
        self.has_last = true;
        copy_into(out, g);
        let m = self.history_f.len();
        if m == 0 {
            return false;
        }
        // normal equations (ΔFᵀΔF + εI) θ = ΔFᵀ f
        let mut a = vec![0.0; m * m];
        let mut b = vec![0.0; m];
        for i in 0..m {
            b[i] = dot(&self.history_f[i], &self.last_f);
            for j in 0..=i {
                let v = dot(&self.history_f[i], &self.history_f[j]);
                a[i * m + j] = v;
                a[j * m + i] = v;
            }
        }
        let trace: Real = (0..m).map(|i| a[i * m + i]).sum();
        if !(trace > 0.0 && trace.is_finite()) {
            return false;
        }
        for i in 0..m {
            a[i * m + i] += 1e-10 * trace / m as Real;
        }
        let Some(theta) = solve_dense(&mut a, &mut b, m) else {
            return false;
        };
        for (t, dg) in theta.iter().zip(&self.history_g) {
            out.par_iter_mut()
                .zip(dg.par_iter())
                .for_each(|(o, d)| *o -= *d * *t);
        }
        true
    }

    /// Anderson's safeguard: forget the history.
    pub fn reset_anderson(&mut self) {
        self.has_last = false;
        self.history_g.clear();
        self.history_f.clear();
    }
}

/// `dst ← src`, resizing.
pub(crate) fn copy_into(dst: &mut Vec<Vec3>, src: &[Vec3]) {
    dst.clear();
    dst.extend_from_slice(src);
}

/// `Σ a_i · b_i`, in a fixed order (chunks summed in sequence: thread-count independent).
pub(crate) fn dot(a: &[Vec3], b: &[Vec3]) -> Real {
    a.par_chunks(1024)
        .zip(b.par_chunks(1024))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x.dot(*y)).sum::<Real>())
        .collect::<Vec<_>>()
        .into_iter()
        .sum()
}

/// Gaussian elimination with partial pivoting of an `m × m` system (row-major `a`).
fn solve_dense(a: &mut [Real], b: &mut [Real], m: usize) -> Option<Vec<Real>> {
    for c in 0..m {
        let pivot = (c..m).max_by(|&i, &j| a[i * m + c].abs().total_cmp(&a[j * m + c].abs()))?;
        if a[pivot * m + c].abs() < 1e-300 {
            return None;
        }
        if pivot != c {
            for k in 0..m {
                a.swap(c * m + k, pivot * m + k);
            }
            b.swap(c, pivot);
        }
        for r in c + 1..m {
            let factor = a[r * m + c] / a[c * m + c];
            for k in c..m {
                a[r * m + k] -= factor * a[c * m + k];
            }
            b[r] -= factor * b[c];
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let s: Real = (r + 1..m).map(|k| a[r * m + k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r * m + r];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for m in SolverMethod::ALL {
            assert_eq!(m.name().parse::<SolverMethod>().unwrap(), m);
            let toml = format!("m = \"{}\"", m.name());
            #[derive(Deserialize)]
            struct T {
                m: SolverMethod,
            }
            assert_eq!(toml::from_str::<T>(&toml).unwrap().m, m);
        }
        assert!("jacobi".parse::<SolverMethod>().is_err());
    }

    #[test]
    fn chebyshev_weights_follow_the_recurrence() {
        let mut a = Acceleration {
            rho: 0.9,
            ..Default::default()
        };
        let w: Vec<_> = (0..5).map(|_| a.next_omega(2)).collect();
        assert_eq!(&w[..2], &[1.0, 1.0]);
        assert!((w[2] - 2.0 / (2.0 - 0.81)).abs() < 1e-15);
        assert!((w[3] - 4.0 / (4.0 - 0.81 * w[2])).abs() < 1e-15);
        // ω converges to 2 / (1 + √(1 − ρ²))
        let limit = 2.0 / (1.0 + (1.0 - 0.81f64).sqrt());
        let mut last = 0.0;
        for _ in 0..200 {
            last = a.next_omega(2);
        }
        assert!((last - limit).abs() < 1e-9);
    }

    #[test]
    fn anderson_solves_a_linear_fixed_point_exactly() {
        // 𝒢(y) = y + c − B y with B diagonal per component: Anderson with m ≥ the number of
        // distinct eigenvalues reaches the fixed point y = B⁻¹ c in that many steps
        let scales = [0.5, 0.2, 0.9];
        let c = Vec3::new(1.0, 2.0, 3.0);
        let map = |y: &[Vec3]| -> Vec<Vec3> {
            y.iter()
                .map(|p| *p + c - Vec3::new(p.x * scales[0], p.y * scales[1], p.z * scales[2]))
                .collect()
        };
        let solution = Vec3::new(c.x / scales[0], c.y / scales[1], c.z / scales[2]);
        let mut acc = Acceleration::default();
        let mut y = vec![Vec3::ZERO];
        let mut out = Vec::new();
        for _ in 0..5 {
            let g = map(&y);
            acc.anderson(&y, &g, 5, &mut out);
            y = out.clone();
        }
        assert!((y[0] - solution).length() < 1e-6, "{:?}", y[0]);
    }

    #[test]
    fn dense_solve() {
        let mut a = vec![0.0, 2.0, 1.0, 1.0];
        let mut b = vec![4.0, 3.0];
        let x = solve_dense(&mut a, &mut b, 2).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-14 && (x[1] - 2.0).abs() < 1e-14);
    }
}
