//! The `Model` as the kernels read it: plain-data structs in f32, laid out as `ppd.wgsl`
//! declares them (every field a `vec4` or a `mat3x3` of 16-byte columns).

use crate::material::Material;
use crate::math::{Mat3, Real, Vec3};
use crate::model::Model;
use bytemuck::{Pod, Zeroable};

/// `VertexConst` of `ppd.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct VertexConst {
    pub kinv: [[f32; 4]; 3],
    pub rest_normal: [f32; 4],
    pub bond_sum: [f32; 4],
    pub load: [f32; 4],
    pub scalars: [f32; 4],
    pub ranges: [u32; 4],
    pub flags: [u32; 4],
}

/// `Bond` of `ppd.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Bond {
    pub rest: [f32; 4],
    pub other: [u32; 4],
}

/// `Membrane` of `ppd.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Membrane {
    pub kind: [i32; 4],
    pub values: [f32; 4],
}

/// `Params` of `ppd.wgsl` (the uniform).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Params {
    pub n: u32,
    pub workgroups: u32,
    pub step_length: u32,
    /// 0: `ppd`, 1: `ppd-chebyshev`.
    pub method: u32,
    pub h: f32,
    pub h2: f32,
    pub force_tolerance: f32,
    pub tolerance: f32,
    pub gravity: [f32; 4],
    pub free_count: f32,
    pub chebyshev_delay: u32,
    pub chebyshev_rho: f32,
    pub pad: f32,
}

/// `Control` of `ppd.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Control {
    pub done: u32,
    pub iterations: u32,
    pub step: u32,
    pub diverged: u32,
    pub force: f32,
    pub moved: f32,
    pub omega: f32,
    pub rho: f32,
    pub count: u32,
    pub since_check: u32,
    pub has_older: u32,
    pub rollbacks: u32,
    pub accept: u32,
    pub pad: [u32; 3],
}

/// `StepStat` of `ppd.wgsl`: one step's outcome.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct StepStat {
    pub iterations: u32,
    pub at_cap: u32,
    pub diverged: u32,
    pub rollbacks: u32,
    pub worst: f32,
    pub mean: f32,
    pub moved: f32,
    pub pad: f32,
}

/// `Terms` of `ppd.wgsl`: pass A's output for vertex i (`kernels::NeighborTerms` and the block
/// `B_i`), columns padded to four.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Terms {
    pub bond_matrix: [[f32; 4]; 3],
    pub residual_block: [[f32; 4]; 3],
    pub block: [[f32; 4]; 3],
    pub normal_gradient: [f32; 4],
    pub self_gradient: [f32; 4],
}

/// Bytes of the kernels' per-vertex `Terms` (three `mat3x3`, two `vec4`).
pub const TERMS_BYTES: u64 = std::mem::size_of::<Terms>() as u64;

pub fn vec4(v: Vec3, w: Real) -> [f32; 4] {
    [v.x as f32, v.y as f32, v.z as f32, w as f32]
}

fn mat(m: &Mat3) -> [[f32; 4]; 3] {
    [
        vec4(m.x_axis, 0.0),
        vec4(m.y_axis, 0.0),
        vec4(m.z_axis, 0.0),
    ]
}

/// A position as `hi + lo`, two f32 (`hi` the nearest f32, `lo` what it leaves).
pub fn split(p: Vec3) -> ([f32; 4], [f32; 4]) {
    let hi = p.as_vec3();
    let lo = p - hi.as_dvec3();
    ([hi.x, hi.y, hi.z, 0.0], vec4(lo, 0.0))
}

/// Positions as the kernels hold them: `hi` at `2i`, `lo` at `2i + 1` ([`split`]).
pub fn split_all(positions: &[Vec3]) -> Vec<[f32; 4]> {
    positions
        .iter()
        .flat_map(|p| {
            let (hi, lo) = split(*p);
            [hi, lo]
        })
        .collect()
}

/// The per-vertex constants.
pub fn vertices(model: &Model) -> Vec<VertexConst> {
    (0..model.vertex_count())
        .map(|i| {
            let load = model.external_forces[i] / model.masses[i];
            VertexConst {
                kinv: mat(&model.inverse_shape_tensor[i]),
                rest_normal: vec4(model.rest_normals[i], model.normal_weight[i]),
                bond_sum: vec4(model.bond_sum[i], model.preconditioner_scale[i]),
                load: vec4(load, model.volumes[i]),
                scalars: [
                    model.masses[i] as f32,
                    model.bending_coefficient[i] as f32,
                    model.stabilization_coefficient[i] as f32,
                    0.0,
                ],
                ranges: [
                    model.bond_offsets[i],
                    model.bond_offsets[i + 1],
                    model.fan_offsets[i],
                    model.fan_offsets[i + 1],
                ],
                flags: [model.membrane_of[i], model.kinematic[i] as u32, 0, 0],
            }
        })
        .collect()
}

/// The bonds.
pub fn bonds(model: &Model) -> Vec<Bond> {
    (0..model.bond_neighbor.len())
        .map(|k| {
            let [plus, minus] = model.bond_wings[k];
            Bond {
                rest: vec4(model.bond_rest[k], model.bond_weight[k]),
                other: [
                    model.bond_neighbor[k],
                    (model.bond_weight_back[k] as f32).to_bits(),
                    plus,
                    minus,
                ],
            }
        })
        .collect()
}

/// The membranes' laws.
pub fn membranes(model: &Model) -> Vec<Membrane> {
    model
        .membranes
        .iter()
        .map(|m| {
            let (kind, n, s0, s1) = match m.material {
                Material::NeoHookean(l) => (0, 0, l.s0, l.s1),
                Material::Stretching(l) => (1, l.n, l.s0, 0.0),
                Material::Stvk(l) => (2, 0, l.s0, l.s1),
            };
            Membrane {
                kind: [kind, n, 0, 0],
                values: [s0 as f32, s1 as f32, m.clamp.min as f32, m.clamp.max as f32],
            }
        })
        .collect()
}
