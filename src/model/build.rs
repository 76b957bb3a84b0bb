//! [`ModelBuilder`]: membranes, handles, loads and obstacles in; a validated [`Model`] out.

use super::{weights, Air, Handle, MembraneConstants, Model, Obstacle, RigidMotion, NO_VERTEX};
use crate::error::{Error, Result};
use crate::material::{Material, StrainLimit, StretchClamp};
use crate::math::{outer, Mat3, Real, Vec3};
use crate::mesh::TriMesh;
use serde::{Deserialize, Serialize};

/// The default bending length `ℓ_b` [m]: the mesh spacing of Table 1's cloths at the paper's
/// sizes (6.0–7.0 mm: the 40K-vertex antependium and cloths over the ball, the skirt, the dress,
/// the panda's target). The paper's Eq. 41 measures bonds in units of the vertex's longest rest
/// bond, so its bending rigidity is `k_b δ²` for a mesh of bond length δ; a fixed `ℓ_b = δ_paper`
/// gives Table 1's `k_b` the paper's effect at the paper's resolution and the same effect at
/// every other resolution.
pub const DEFAULT_BENDING_LENGTH: Real = 0.007;

/// Physical parameters of one membrane, in the units of the paper's Table 1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MembraneParams {
    /// Stretching law and its moduli.
    pub material: Material,
    /// Bending stiffness as a multiple of `s₀` (Table 1's `k_b` column).
    pub bending: Real,
    /// Bending reference length `ℓ_b` [m]: the bending energy per unit area of a uniformly
    /// curved membrane (curvature c) is `k_b ℓ_b² c² / 2`, independent of the mesh. Default:
    /// [`DEFAULT_BENDING_LENGTH`], the bond length of Table 1's meshes, over which the paper's
    /// Eq. 41 lets its `k_b` act (docs/scenes.md, "Bending").
    pub bending_length: Option<Real>,
    /// Thickness ξ [m]: the distance kept from obstacles and other membranes (paper: "measured
    /// from surface to the mid-surface"). Elasticity is integrated over the mid-surface, so it
    /// does not change the stiffness.
    pub thickness: Real,
    /// Areal density [kg/m²] (a volumetric density ρ gives ρ × full thickness).
    pub density: Real,
    /// Strain limiter.
    pub clamp: StretchClamp,
    /// Strict strain limits on the triangles' principal stretches (none by default).
    pub strain_limit: StrainLimit,
    /// Hourglass control η: stiffness of the in-plane part of the 1-ring's departure from the
    /// best-fit linear map, as a multiple of `s₀` (correspondence peridynamics has zero-energy
    /// modes without it; it vanishes for affine deformations and as the mesh is refined).
    pub stabilization: Real,
    /// Coulomb friction coefficient μ of self-contact (between this membrane and any membrane;
    /// a pair uses the larger of its two coefficients).
    pub friction: Real,
}

impl Default for MembraneParams {
    fn default() -> Self {
        MembraneParams {
            material: Material::default(),
            bending: 0.0,
            bending_length: None,
            thickness: 0.0015,
            density: 0.2,
            clamp: StretchClamp::default(),
            strain_limit: StrainLimit::default(),
            stabilization: 0.5,
            friction: 0.3,
        }
    }
}

/// Builds a [`Model`].
#[derive(Default)]
pub struct ModelBuilder {
    positions: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    membrane_of: Vec<u32>,
    membrane_offsets: Vec<u32>,
    membrane_triangle_offsets: Vec<u32>,
    membranes: Vec<MembraneConstants>,
    handles: Vec<Handle>,
    loads: Vec<(Vec<u32>, Vec3)>,
    gravity: Vec3,
    obstacles: Vec<Obstacle>,
    air: Air,
}

impl ModelBuilder {
    /// An empty builder with standard gravity `(0, −9.8, 0)`.
    pub fn new() -> Self {
        ModelBuilder {
            gravity: Vec3::new(0.0, -9.8, 0.0),
            ..Default::default()
        }
    }

    /// Sets the gravitational acceleration.
    pub fn gravity(&mut self, g: Vec3) -> &mut Self {
        self.gravity = g;
        self
    }

    /// Sets the air the membranes move through (drag and wind).
    pub fn air(&mut self, air: Air) -> &mut Self {
        self.air = air;
        self
    }

    /// Adds a membrane (its mesh must already be validated); returns its global vertex range.
    pub fn add_membrane(
        &mut self,
        mesh: &TriMesh,
        params: &MembraneParams,
    ) -> Result<std::ops::Range<usize>> {
        let name = format!("membrane {}", self.membranes.len());
        params
            .material
            .validate()
            .map_err(|m| Error::Model(format!("{name}: {m}")))?;
        for (key, v) in [
            ("thickness", params.thickness),
            ("density", params.density),
            (
                "bending_length",
                params.bending_length.unwrap_or(DEFAULT_BENDING_LENGTH),
            ),
            ("stabilization", params.stabilization + Real::MIN_POSITIVE),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Model(format!("{name}: {key} must be > 0, got {v}")));
            }
        }
        if !(params.friction.is_finite() && params.friction >= 0.0) {
            return Err(Error::Model(format!(
                "{name}: friction must be ≥ 0, got {}",
                params.friction
            )));
        }
        if !(params.bending.is_finite() && params.bending >= 0.0) {
            return Err(Error::Model(format!(
                "{name}: bending must be ≥ 0, got {}",
                params.bending
            )));
        }
        if !(params.clamp.min > 0.0 && params.clamp.min < 1.0 && params.clamp.max > 1.0) {
            return Err(Error::Model(format!(
                "{name}: clamp must satisfy 0 < min < 1 < max, got [{}, {}]",
                params.clamp.min, params.clamp.max
            )));
        }
        params
            .strain_limit
            .validate()
            .map_err(|m| Error::Model(format!("{name}: {m}")))?;
        let offset = self.positions.len();
        if self.membrane_offsets.is_empty() {
            self.membrane_offsets.push(0);
            self.membrane_triangle_offsets.push(0);
        }
        let id = self.membranes.len() as u32;
        self.positions.extend_from_slice(&mesh.positions);
        self.membrane_of
            .extend(std::iter::repeat_n(id, mesh.positions.len()));
        self.triangles
            .extend(mesh.triangles.iter().map(|t| t.map(|v| v + offset as u32)));
        self.membranes.push(MembraneConstants {
            material: params.material,
            clamp: params.clamp,
            strain_limit: params.strain_limit,
            barrier: params.strain_limit.barrier(params.material.s0()),
            bending_stiffness: params.bending * params.material.s0(),
            bending_length: params.bending_length.unwrap_or(DEFAULT_BENDING_LENGTH),
            stabilization: params.stabilization,
            thickness: params.thickness,
            density: params.density,
            friction: params.friction,
        });
        self.membrane_offsets.push(self.positions.len() as u32);
        self.membrane_triangle_offsets
            .push(self.triangles.len() as u32);
        Ok(offset..self.positions.len())
    }

    /// Drives `vertices` (global indices) by `motion`; a fixed motion pins them.
    pub fn add_handle(&mut self, vertices: Vec<u32>, motion: RigidMotion) -> &mut Self {
        self.handles.push(Handle {
            vertices,
            motion,
            targets: None,
        });
        self
    }

    /// Applies a constant total force [N] spread over `vertices` in proportion to their mass.
    pub fn add_load(&mut self, vertices: Vec<u32>, total_force: Vec3) -> &mut Self {
        self.loads.push((vertices, total_force));
        self
    }

    /// Adds a rigid obstacle.
    pub fn add_obstacle(&mut self, obstacle: Obstacle) -> &mut Self {
        self.obstacles.push(obstacle);
        self
    }

    /// Number of vertices added so far.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Builds the model: adjacency, masses, shape tensors.
    pub fn build(self) -> Result<Model> {
        let n = self.positions.len();
        if n == 0 {
            return Err(Error::Model("the scene has no membrane vertices".into()));
        }
        let adjacency = Adjacency::new(n, &self.triangles);
        let mut masses = vec![0.0; n];
        let mut volumes = vec![0.0; n];
        for t in &self.triangles {
            let [a, b, c] = t.map(|v| self.positions[v as usize]);
            let area = 0.5 * (b - a).cross(c - a).length();
            for &v in t {
                let mc = &self.membranes[self.membrane_of[v as usize] as usize];
                volumes[v as usize] += area / 3.0;
                masses[v as usize] += area * mc.density / 3.0;
            }
        }
        // first pass: rest normals and bonds
        let mut rest_normals = Vec::with_capacity(n);
        let mut bond_rest = Vec::with_capacity(adjacency.bond_neighbor.len());
        for i in 0..n {
            let xi = self.positions[i];
            let range = adjacency.bond_offsets[i] as usize..adjacency.bond_offsets[i + 1] as usize;
            if range.is_empty() {
                return Err(Error::Model(format!(
                    "vertex {i} belongs to no triangle (remove unreferenced vertices)"
                )));
            }
            for b in range {
                bond_rest.push(self.positions[adjacency.bond_neighbor[b] as usize] - xi);
            }
            let fans = adjacency.fan_offsets[i] as usize..adjacency.fan_offsets[i + 1] as usize;
            let normal_sum: Vec3 = adjacency.fan_pairs[fans]
                .iter()
                .map(|&[a, b]| {
                    (self.positions[a as usize] - xi).cross(self.positions[b as usize] - xi)
                })
                .sum();
            let normal = normal_sum.normalize_or_zero();
            if normal == Vec3::ZERO {
                return Err(Error::Model(format!(
                    "vertex {i}: its triangles have no area, the normal is undefined"
                )));
            }
            rest_normals.push(normal);
        }
        let interior: Vec<bool> = (0..n)
            .map(|i| {
                let range =
                    adjacency.bond_offsets[i] as usize..adjacency.bond_offsets[i + 1] as usize;
                adjacency.bond_wings[range]
                    .iter()
                    .all(|w| w[0] != NO_VERTEX && w[1] != NO_VERTEX)
            })
            .collect();
        // bond weights with a vanishing tangential first moment (model::weights)
        let bond_range =
            |i: usize| adjacency.bond_offsets[i] as usize..adjacency.bond_offsets[i + 1] as usize;
        let graph = weights::BondGraph {
            positions: &self.positions,
            offsets: &adjacency.bond_offsets,
            neighbor: &adjacency.bond_neighbor,
            normals: &rest_normals,
            interior: &interior,
            rest: &bond_rest,
        };
        let bond_weight = weights::patch_test_weights(&graph, &volumes);
        let bond_weight_back: Vec<Real> =
            super::reverse_bonds(&adjacency.bond_offsets, &adjacency.bond_neighbor)
                .into_iter()
                .map(|r| bond_weight[r as usize])
                .collect();
        // second pass: shape tensors (Eq. 13) with the weights, and the per-vertex constants
        let mut inverse_shape_tensor = vec![Mat3::IDENTITY; n];
        let mut normal_weight = vec![0.0; n];
        let mut preconditioner_scale = vec![0.0; n];
        let mut bending_coefficient = vec![0.0; n];
        let mut stabilization_coefficient = vec![0.0; n];
        let mut bond_sum = vec![Vec3::ZERO; n];
        for i in 0..n {
            let range = adjacency.bond_offsets[i] as usize..adjacency.bond_offsets[i + 1] as usize;
            let mut k_in = Mat3::ZERO;
            let mut s4 = 0.0;
            let mut sum = Vec3::ZERO;
            for b in range {
                let (xij, w) = (bond_rest[b], bond_weight[b]);
                k_in += outer(xij, xij) * w;
                s4 += xij.length_squared().powi(2);
                sum += xij * w;
            }
            let normal = rest_normals[i];
            let kappa = 0.5 * (k_in.x_axis.x + k_in.y_axis.y + k_in.z_axis.z);
            let k = k_in + outer(normal, normal) * kappa;
            let det = k.determinant();
            if !(det.is_finite() && det > 1e-12 * kappa.powi(3)) {
                return Err(Error::Model(format!(
                    "vertex {i}: shape tensor is singular (its 1-ring is degenerate)"
                )));
            }
            let mc = &self.membranes[self.membrane_of[i] as usize];
            inverse_shape_tensor[i] =
                shape_tensor(&bond_rest, &bond_weight, bond_range(i), normal).0;
            normal_weight[i] = kappa;
            preconditioner_scale[i] = volumes[i] / kappa;
            // β_i = k_b ℓ_b² V_i / (2 ē_i) gives the energy density k_b ℓ_b² c² / 2 of a
            // cylindrical curvature c (averaged over its direction; bending_moment)
            let length = mc.bending_length;
            let moment = bending_moment(
                &bond_rest[bond_range(i)],
                &bond_weight[bond_range(i)],
                normal,
            )
            .max(1e-6 * s4);
            bending_coefficient[i] =
                mc.bending_stiffness * length * length * volumes[i] / (2.0 * moment);
            // In-plane residual r̃ ~ d for an hourglass mode of amplitude d: weigh it like a strain
            // d/|ξ| over the vertex volume, V s₀ η / Σ|ξ|² = η s₀ c_i / 2.
            stabilization_coefficient[i] =
                mc.stabilization * mc.material.s0() * volumes[i] / (2.0 * kappa);
            bond_sum[i] = sum;
        }
        let mut kinematic = vec![false; n];
        for h in &self.handles {
            for &v in &h.vertices {
                let v = v as usize;
                if v >= n {
                    return Err(Error::Model(format!(
                        "a handle refers to vertex {v} but the scene has {n} vertices"
                    )));
                }
                if kinematic[v] {
                    return Err(Error::Model(format!("vertex {v} is driven by two handles")));
                }
                kinematic[v] = true;
            }
        }
        let mut external_forces = vec![Vec3::ZERO; n];
        for (vs, f) in &self.loads {
            let total: Real = vs.iter().map(|&v| masses[v as usize]).sum();
            if vs.iter().any(|&v| v as usize >= n) || total <= 0.0 {
                return Err(Error::Model("a load refers to missing vertices".into()));
            }
            for &v in vs {
                external_forces[v as usize] += *f * (masses[v as usize] / total);
            }
        }
        Ok(Model {
            rest_positions: self.positions,
            masses,
            volumes,
            membrane_of: self.membrane_of,
            inverse_shape_tensor,
            rest_normals,
            normal_weight,
            preconditioner_scale,
            bending_coefficient,
            stabilization_coefficient,
            bond_sum,
            bond_offsets: adjacency.bond_offsets,
            bond_neighbor: adjacency.bond_neighbor,
            bond_rest,
            bond_weight_back,
            bond_weight,
            bond_wings: adjacency.bond_wings,
            fan_offsets: adjacency.fan_offsets,
            fan_pairs: adjacency.fan_pairs,
            triangles: self.triangles,
            membrane_offsets: self.membrane_offsets,
            membrane_triangle_offsets: self.membrane_triangle_offsets,
            membranes: self.membranes,
            kinematic,
            handles: self.handles,
            external_forces,
            gravity: self.gravity,
            obstacles: self.obstacles,
            air: self.air,
        })
    }
}

/// `K_i⁻¹` (Eq. 13) with bond weights and the normal bond weighted by the mean in-plane
/// eigenvalue `κ̄` (so that `K ≈ κ̄ I`, Eq. 22); returns `(K⁻¹, κ̄)`. A singular `K` (degenerate
/// 1-ring) gives a non-finite inverse, which the caller reports.
pub(super) fn shape_tensor(
    bond_rest: &[Vec3],
    bond_weight: &[Real],
    range: std::ops::Range<usize>,
    normal: Vec3,
) -> (Mat3, Real) {
    let mut k_in = Mat3::ZERO;
    for b in range {
        k_in += outer(bond_rest[b], bond_rest[b]) * bond_weight[b];
    }
    let kappa = 0.5 * (k_in.x_axis.x + k_in.y_axis.y + k_in.z_axis.z);
    ((k_in + outer(normal, normal) * kappa).inverse(), kappa)
}

/// 1-ring adjacency in CSR form.
struct Adjacency {
    bond_offsets: Vec<u32>,
    bond_neighbor: Vec<u32>,
    bond_wings: Vec<[u32; 2]>,
    fan_offsets: Vec<u32>,
    fan_pairs: Vec<[u32; 2]>,
}

impl Adjacency {
    fn new(n: usize, triangles: &[[u32; 3]]) -> Self {
        // fans: for each vertex, (a, b) with (i, a, b) counter-clockwise
        let mut fan_count = vec![0u32; n + 1];
        for t in triangles {
            for &v in t {
                fan_count[v as usize + 1] += 1;
            }
        }
        let fan_offsets = prefix_sum(fan_count);
        let mut fill = fan_offsets.clone();
        let mut fan_pairs = vec![[0u32; 2]; triangles.len() * 3];
        for t in triangles {
            for k in 0..3 {
                let (i, a, b) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
                fan_pairs[fill[i as usize] as usize] = [a, b];
                fill[i as usize] += 1;
            }
        }
        // bonds: sorted unique neighbours, with wings from the fans
        let mut bond_offsets = Vec::with_capacity(n + 1);
        let mut bond_neighbor = Vec::new();
        let mut bond_wings = Vec::new();
        bond_offsets.push(0u32);
        let mut ring: Vec<u32> = Vec::new();
        for i in 0..n {
            let fans = &fan_pairs[fan_offsets[i] as usize..fan_offsets[i + 1] as usize];
            ring.clear();
            ring.extend(fans.iter().flat_map(|p| p.iter().copied()));
            ring.sort_unstable();
            ring.dedup();
            for &j in &ring {
                // k₊: triangle (i, k₊, j) → fan pair (k₊, j); k₋: triangle (i, j, k₋) → (j, k₋)
                let plus = fans.iter().find(|p| p[1] == j).map_or(NO_VERTEX, |p| p[0]);
                let minus = fans.iter().find(|p| p[0] == j).map_or(NO_VERTEX, |p| p[1]);
                bond_neighbor.push(j);
                bond_wings.push([plus, minus]);
            }
            bond_offsets.push(bond_neighbor.len() as u32);
        }
        Adjacency {
            bond_offsets,
            bond_neighbor,
            bond_wings,
            fan_offsets,
            fan_pairs,
        }
    }
}

fn prefix_sum(mut counts: Vec<u32>) -> Vec<u32> {
    for k in 1..counts.len() {
        counts[k] += counts[k - 1];
    }
    counts
}

/// `ē_i`: the 1-ring's weighted squared normal residual `Σ_j ω_j (h_j − t·ξ_j)²` per unit
/// curvature² of a cylinder, averaged over the cylinder's direction — the bending energy the
/// kernel's `β Σ ω (n̄·r)²` stores per unit β and c² (docs/scenes.md, "Bending").
///
/// A surface of curvature c across the tangent direction e lifts bond ξ by `h = c (ξ·e)² / 2`;
/// the linear fit `F` (the weighted least-squares tilt `t`, Eq. 14) absorbs the part of `h`
/// linear in ξ (a 1-ring that is not point-symmetric), so the residual is `h − t·ξ`. Three
/// directions 60° apart average a fourth-degree form in e exactly.
pub fn bending_moment(bonds: &[Vec3], weights: &[Real], normal: Vec3) -> Real {
    let e1 = normal.any_orthonormal_vector();
    let e2 = normal.cross(e1);
    let planar: Vec<(Real, Real)> = bonds.iter().map(|b| (b.dot(e1), b.dot(e2))).collect();
    let (mut kxx, mut kxy, mut kyy) = (0.0, 0.0, 0.0);
    for (&(a, b), &w) in planar.iter().zip(weights) {
        kxx += w * a * a;
        kxy += w * a * b;
        kyy += w * b * b;
    }
    let det = kxx * kyy - kxy * kxy;
    let mut total = 0.0;
    for k in 0..3 {
        let (sin, cos) = (k as Real * std::f64::consts::PI / 3.0).sin_cos();
        let lift = |(a, b): (Real, Real)| 0.5 * (a * cos + b * sin).powi(2);
        let (mut ga, mut gb) = (0.0, 0.0);
        for (&p, &w) in planar.iter().zip(weights) {
            ga += w * lift(p) * p.0;
            gb += w * lift(p) * p.1;
        }
        let (ta, tb) = if det > 1e-12 * (kxx + kyy).powi(2) {
            ((kyy * ga - kxy * gb) / det, (kxx * gb - kxy * ga) / det)
        } else {
            (0.0, 0.0)
        };
        for (&p, &w) in planar.iter().zip(weights) {
            let r = lift(p) - ta * p.0 - tb * p.1;
            total += w * r * r;
        }
    }
    total / 3.0
}
