//! The static [`Model`] (structure of arrays, built once, never changed by a step) and the
//! changing [`State`].
//!
//! Per vertex `i` the model stores what paper §3.1–3.2 needs: rest position `x_i`, mass
//! `m_i = ρ_A A_i` and peridynamic volume `V_i = A_i` (`A_i` = one third of the incident triangle
//! areas, so a refined mesh means the same material; the membrane is integrated over its
//! mid-surface, so `s₀` and `k_b` are membrane moduli in N/m and `ρ_A` an areal density), the
//! inverse shape tensor `K_i⁻¹` (Eq. 13) with its Kirchhoff–Love virtual normal bond (Eq. 12),
//! and the 1-ring bonds in CSR form.

mod build;
pub mod motion;
pub mod obstacle;
pub mod obstacle_frame;
pub mod sdf;
pub mod weights;

pub use build::{MembraneParams, ModelBuilder, DEFAULT_BENDING_LENGTH};
pub use motion::RigidMotion;
pub use obstacle::{Obstacle, Shape};
pub use sdf::SignedDistanceGrid;

use crate::material::{Law, Material, StrainLimit, StretchBarrier, StretchClamp};
use crate::math::{Mat3, Real, Vec3};

/// "No vertex" marker in [`Model::bond_wings`].
pub const NO_VERTEX: u32 = u32::MAX;

/// Per bond `i → j` of the CSR `(offsets, neighbor)`, the index of its reverse `j → i` (the bond
/// itself where there is none; the 1-rings of a manifold mesh always have it).
pub fn reverse_bonds(offsets: &[u32], neighbor: &[u32]) -> Vec<u32> {
    let bonds = |i: usize| offsets[i] as usize..offsets[i + 1] as usize;
    (0..offsets.len() - 1)
        .flat_map(|i| {
            bonds(i).map(move |b| {
                let j = neighbor[b] as usize;
                bonds(j).find(|&r| neighbor[r] as usize == i).unwrap_or(b) as u32
            })
        })
        .collect()
}

/// Per-membrane constants (one entry per membrane added to the builder).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MembraneConstants {
    /// Stretching law.
    pub material: Material,
    /// Strain limiter applied before stresses are evaluated.
    pub clamp: StretchClamp,
    /// Strict bounds on the principal stretches of the membrane's triangles.
    pub strain_limit: StrainLimit,
    /// The strain limit's barrier on the triangles in `newton-pcg`'s potential
    /// (`strain_limit.barrier(s₀)`; `solver::strain_barrier`).
    pub barrier: Option<StretchBarrier>,
    /// Absolute bending stiffness `k_b` [N/m] (the scene gives it as a multiple of `s₀`).
    pub bending_stiffness: Real,
    /// Bending reference length `ℓ_b` [m] (see [`MembraneParams::bending_length`]).
    pub bending_length: Real,
    /// Shell thickness ξ [m].
    pub thickness: Real,
    /// Areal density [kg/m²].
    pub density: Real,
    /// Hourglass control η (multiple of `s₀`).
    pub stabilization: Real,
    /// Self-contact Coulomb friction coefficient μ.
    pub friction: Real,
}

/// A set of vertices moved by a scripted rigid motion (a pin is a handle that does not move).
#[derive(Clone, Debug, PartialEq)]
pub struct Handle {
    /// Global vertex indices.
    pub vertices: Vec<u32>,
    /// Their motion, applied to their t = 0 positions.
    pub motion: RigidMotion,
    /// Positions set from outside between steps (the Python API's handle targets), one per
    /// vertex: prescribed from the next step on in place of `motion`, reached at its end along
    /// the same swept path as a scripted motion.
    pub targets: Option<Vec<Vec3>>,
}

impl MembraneConstants {
    /// The law the kernels evaluate: `material` inside `clamp`.
    #[inline]
    pub fn law(&self) -> Law {
        Law {
            material: self.material,
            clamp: self.clamp,
        }
    }
}

impl Handle {
    /// The prescribed position of its `k`-th vertex at time `t`, from its t = 0 position `p0`.
    pub fn position(&self, k: usize, p0: Vec3, t: Real) -> Vec3 {
        match &self.targets {
            Some(targets) => targets[k],
            None => self.motion.apply(p0, t),
        }
    }
}

/// Everything that does not change during a simulation (SoA, indices are global vertex ids).
#[derive(Clone, Debug)]
pub struct Model {
    /// Rest positions `x_i` [m].
    pub rest_positions: Vec<Vec3>,
    /// Lumped masses `m_i` [kg].
    pub masses: Vec<Real>,
    /// Peridynamic volumes `V_i`: the vertex's share of mid-surface area [m²].
    pub volumes: Vec<Real>,
    /// Membrane of each vertex (index into [`Model::membranes`]).
    pub membrane_of: Vec<u32>,
    /// `K_i⁻¹`, Eq. 13, with the normal bond weighted as described in [`Model::normal_weight`].
    pub inverse_shape_tensor: Vec<Mat3>,
    /// Rest unit normal `n̄_i` (area-weighted over the 1-ring).
    pub rest_normals: Vec<Vec3>,
    /// Weight `w⊥_i` of the virtual normal bond: the virtual bond `x⊥ = n̄` enters `K_i` as
    /// `w⊥ n̄ n̄ᵀ` with `w⊥` = the mean in-plane eigenvalue `κ̄_i`, so that `K_i ≈ κ̄_i I`
    /// (the isotropy Eq. 22 assumes; method notes §2).
    pub normal_weight: Vec<Real>,
    /// `c_i = V_i / κ̄_i`: the scale of the implicit force-state block of Eq. 23.
    pub preconditioner_scale: Vec<Real>,
    /// `β_i`: with `r̃_ij = F_i⁻¹(y_j − y_i) − (x_j − x_i)` (Eq. 41's bending measure), the
    /// bending energy of vertex i is `β_i Σ_j (n̄_i · r̃_ij)²`.
    pub bending_coefficient: Vec<Real>,
    /// `γ_i`: hourglass control energy `γ_i Σ_j ‖(I − n̄_i n̄_iᵀ) r̃_ij‖²` (in-plane part of r̃).
    pub stabilization_coefficient: Vec<Real>,
    /// `Σ_j ω_ij (x_j − x_i)` over the 1-ring.
    pub bond_sum: Vec<Vec3>,
    /// CSR offsets into the bond arrays (`vertex_count + 1` entries).
    pub bond_offsets: Vec<u32>,
    /// Neighbour `j` of each bond `i → j`.
    pub bond_neighbor: Vec<u32>,
    /// Rest bond `ξ_ij = x_j − x_i`.
    pub bond_rest: Vec<Vec3>,
    /// Bond weight `ω_ij` of bond `i → j` (Eq. 13–14's influence function, directed: `ω_ij`
    /// need not equal `ω_ji`): 1 on point-symmetric 1-rings, elsewhere the positive weights
    /// closest to 1 with which an affine state leaves no interior force (the patch test on
    /// irregular meshes; see [`weights`]).
    pub bond_weight: Vec<Real>,
    /// Per bond `j → i`, the weight `ω_ij` of its reverse (what a gather at j reads of i's terms).
    pub bond_weight_back: Vec<Real>,
    /// For bond `i → j`: `[k₊, k₋]` with triangles `(i, k₊, j)` and `(i, j, k₋)` counter-clockwise
    /// ([`NO_VERTEX`] on a boundary). Used to gather the normal's derivative.
    pub bond_wings: Vec<[u32; 2]>,
    /// CSR offsets into [`Model::fan_pairs`].
    pub fan_offsets: Vec<u32>,
    /// For vertex i, pairs `(a, b)` of its triangles `(i, a, b)` in counter-clockwise order.
    pub fan_pairs: Vec<[u32; 2]>,
    /// All triangles of all membranes (global indices).
    pub triangles: Vec<[u32; 3]>,
    /// First vertex of each membrane, plus the total count at the end.
    pub membrane_offsets: Vec<u32>,
    /// First triangle of each membrane, plus the total count at the end.
    pub membrane_triangle_offsets: Vec<u32>,
    /// Per-membrane constants.
    pub membranes: Vec<MembraneConstants>,
    /// Whether the vertex is driven by a handle (its position is prescribed).
    pub kinematic: Vec<bool>,
    /// Handles (pins and scripted motions).
    pub handles: Vec<Handle>,
    /// Constant external force on each vertex [N] (loads), besides gravity.
    pub external_forces: Vec<Vec3>,
    /// Gravitational acceleration [m/s²].
    pub gravity: Vec3,
    /// Rigid obstacles.
    pub obstacles: Vec<Obstacle>,
    /// The air the membranes move through (no drag by default).
    pub air: Air,
}

/// Air around the membranes: a linear drag `f_i = −c A_i (v_i − w)` on every free vertex,
/// with `c` the drag coefficient per area and `A_i` the vertex's area (its volume `V_i`),
/// against the wind `w` (solver::air_drag).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Air {
    /// Drag coefficient per membrane area `c` [kg/(m² s)]; 0 is a vacuum.
    pub drag: Real,
    /// The air's velocity `w` [m/s].
    pub wind: Vec3,
}

impl Air {
    /// Checks the values serde cannot; the message names the key under `air`.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.drag.is_finite() && self.drag >= 0.0) {
            return Err(format!(
                "air.drag must be a finite number ≥ 0 [kg/(m² s)], got {}",
                self.drag
            ));
        }
        if !self.wind.is_finite() {
            return Err(format!("air.wind must be finite [m/s], got {}", self.wind));
        }
        Ok(())
    }

    /// Whether the air acts on the membranes at all.
    pub fn is_active(&self) -> bool {
        self.drag > 0.0
    }
}

impl Model {
    /// Number of vertices (particles).
    pub fn vertex_count(&self) -> usize {
        self.rest_positions.len()
    }

    /// Bond index range of vertex `i`.
    #[inline]
    pub fn bonds(&self, i: usize) -> std::ops::Range<usize> {
        self.bond_offsets[i] as usize..self.bond_offsets[i + 1] as usize
    }

    /// Fan index range of vertex `i`.
    #[inline]
    pub fn fans(&self, i: usize) -> std::ops::Range<usize> {
        self.fan_offsets[i] as usize..self.fan_offsets[i + 1] as usize
    }

    /// The constants of the membrane vertex `i` belongs to.
    #[inline]
    pub fn membrane(&self, i: usize) -> &MembraneConstants {
        &self.membranes[self.membrane_of[i] as usize]
    }

    /// Bytes held by the model's arrays (per-vertex and per-bond data).
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of_val;
        size_of_val(self.rest_positions.as_slice())
            + size_of_val(self.masses.as_slice())
            + size_of_val(self.volumes.as_slice())
            + size_of_val(self.membrane_of.as_slice())
            + size_of_val(self.inverse_shape_tensor.as_slice())
            + size_of_val(self.rest_normals.as_slice())
            + size_of_val(self.normal_weight.as_slice())
            + size_of_val(self.preconditioner_scale.as_slice())
            + size_of_val(self.bending_coefficient.as_slice())
            + size_of_val(self.stabilization_coefficient.as_slice())
            + size_of_val(self.bond_sum.as_slice())
            + size_of_val(self.bond_offsets.as_slice())
            + size_of_val(self.bond_neighbor.as_slice())
            + size_of_val(self.bond_rest.as_slice())
            + size_of_val(self.bond_weight.as_slice())
            + size_of_val(self.bond_weight_back.as_slice())
            + size_of_val(self.bond_wings.as_slice())
            + size_of_val(self.fan_offsets.as_slice())
            + size_of_val(self.fan_pairs.as_slice())
            + size_of_val(self.triangles.as_slice())
            + size_of_val(self.kinematic.as_slice())
            + size_of_val(self.external_forces.as_slice())
    }

    /// Total mass [kg].
    pub fn total_mass(&self) -> Real {
        self.masses.iter().sum()
    }

    /// Prescribed position of every kinematic vertex at time `t`, given their t = 0 positions.
    pub fn kinematic_targets<'a>(
        &'a self,
        initial: &'a [Vec3],
        t: Real,
    ) -> impl Iterator<Item = (usize, Vec3)> + 'a {
        self.handles.iter().flat_map(move |h| {
            h.vertices.iter().enumerate().map(move |(k, &v)| {
                let v = v as usize;
                (v, h.position(k, initial[v], t))
            })
        })
    }
}

/// What changes: positions and velocities at a time.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Positions `yⁿ` [m].
    pub positions: Vec<Vec3>,
    /// Velocities `vⁿ` [m/s].
    pub velocities: Vec<Vec3>,
    /// Simulated time [s].
    pub time: Real,
}

impl State {
    /// The state at rest in the model's rest configuration.
    pub fn at_rest(model: &Model) -> Self {
        State {
            positions: model.rest_positions.clone(),
            velocities: vec![Vec3::ZERO; model.vertex_count()],
            time: 0.0,
        }
    }

    /// Kinetic energy `Σ ½ m v²` [J].
    pub fn kinetic_energy(&self, model: &Model) -> Real {
        self.velocities
            .iter()
            .zip(&model.masses)
            .map(|(v, m)| 0.5 * m * v.length_squared())
            .sum()
    }

    /// The potential energy of gravity and the constant loads, `−Σ (m_i g + f_i)·y_i` [J]
    /// (zero at the origin).
    pub fn gravitational_energy(&self, model: &Model) -> Real {
        self.positions
            .iter()
            .zip(&model.masses)
            .zip(&model.external_forces)
            .map(|((p, &m), f)| -(model.gravity * m + *f).dot(*p))
            .sum()
    }
}
