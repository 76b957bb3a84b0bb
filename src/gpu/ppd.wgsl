// The paper's global iteration (`solver.method = "ppd"`, one Jacobi sweep, the per-vertex step
// length of Eq. 30–32) as compute kernels, one thread per vertex: the WGSL twins of
// `solver::kernels` (pass A: `evaluate`, pass B: `gather_gradient` + `residual_and_block`,
// pass C: `system_product_with` + `step_length_from`) and `math::svd::svd3`, in f32.
//
// Positions are `x = hi + lo` (two f32 per coordinate, ~48 bits) at the step's start plus the
// step's displacement `d = y − x` (f32): a move `v h` far below f32's resolution at 1 m still
// counts, and every difference `y_j − y_i` is taken part by part. The predictor is kept as its
// displacement `ỹ − x` too. Reductions (the force residual's maximum, the largest move) go
// through per-workgroup partials summed in a fixed order by one workgroup (the same bits on
// every run); a step's stop is a flag on the device (`control.done`), so a whole step is
// recorded without a read-back and the iterations after the stop return at once.

struct Params {
    n: u32,
    workgroups: u32,
    step_length: u32,
    // 0: ppd, 1: ppd-chebyshev
    method: u32,
    h: f32,
    h2: f32,
    force_tolerance: f32,
    tolerance: f32,
    gravity: vec4<f32>,
    free_count: f32,
    chebyshev_delay: u32,
    chebyshev_rho: f32,
    pad: f32,
}

struct VertexConst {
    kinv: mat3x3<f32>,
    // xyz: n̄_i, w: w⊥_i
    rest_normal: vec4<f32>,
    // xyz: Σ ω ξ, w: c_i (the block's scale)
    bond_sum: vec4<f32>,
    // xyz: f_ext / m, w: V_i
    load: vec4<f32>,
    // m_i, β_i, γ_i, 0
    scalars: vec4<f32>,
    // bonds [x, y), fans [z, w)
    ranges: vec4<u32>,
    // membrane, kinematic, 0, 0
    flags: vec4<u32>,
}

struct Bond {
    // xyz: ξ, w: ω of this bond
    rest: vec4<f32>,
    // neighbour, bits of the reverse bond's ω, wing k₊, wing k₋
    other: vec4<u32>,
}

struct Membrane {
    // 0 neo-Hookean, 1 stretching A_n, 2 StVK; n; 0; 0
    kind: vec4<i32>,
    // s0, s1, clamp min, clamp max
    values: vec4<f32>,
}

struct Terms {
    bond_matrix: mat3x3<f32>,
    residual_block: mat3x3<f32>,
    block: mat3x3<f32>,
    normal_gradient: vec4<f32>,
    self_gradient: vec4<f32>,
}

struct Control {
    done: u32,
    iterations: u32,
    step: u32,
    diverged: u32,
    force: f32,
    moved: f32,
    // Chebyshev (`method::Acceleration`): ω, ρ, the iterations since the sequence (re)started,
    // since the last energy check, whether yᵏ⁻¹ is there, the rollbacks, and whether the
    // last energy check accepted the iterate
    omega: f32,
    rho: f32,
    count: u32,
    since_check: u32,
    has_older: u32,
    rollbacks: u32,
    accept: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

struct StepStat {
    iterations: u32,
    at_cap: u32,
    diverged: u32,
    rollbacks: u32,
    worst: f32,
    mean: f32,
    moved: f32,
    pad: f32,
}

const NO_VERTEX: u32 = 0xffffffffu;
const STANDARD_GRAVITY: f32 = 9.81;
const WG: u32 = 64u;
// `method::CHECK_INTERVAL`: iterations between two energy checks of ppd-chebyshev.
const CHECK_INTERVAL: u32 = 8u;
// A rise of the potential within this share of the magnitudes summed into it is no rise (f32's
// counterpart of the CPU's 1e-12: the check compares per-vertex differences from the
// checkpoint, each rounded to ~1e-7 of its terms).
const ENERGY_SLACK: f32 = 1e-5;
// Off-diagonal entries of FᵀF below this fraction of its trace are zero (f32's share of
// `svd::OFF_DIAGONAL_TOLERANCE`: its eigenvalues then err by its square).
const SVD_TOLERANCE: f32 = 1e-7;
const MAX_SWEEPS: u32 = 12u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> vertices: array<VertexConst>;
@group(0) @binding(2) var<storage, read_write> bonds: array<Bond>;
@group(0) @binding(3) var<storage, read_write> fans: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> membranes: array<Membrane>;
// 2i: hi, 2i + 1: lo
@group(0) @binding(5) var<storage, read_write> positions: array<vec4<f32>>;
// 2i: d = y − x, 2i + 1: ỹ − x
@group(0) @binding(6) var<storage, read_write> moves: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> velocities: array<vec4<f32>>;
// the kinematic vertices' prescribed positions at the step's end, 2i: hi, 2i + 1: lo (uploaded
// when they change; a kinematic vertex is set to them, so its position never depends on the
// history of the run, and a resumed run has the same bits)
@group(0) @binding(8) var<storage, read_write> kinematic_target: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> terms: array<Terms>;
// xyz: Δ, w: Δ·r
@group(0) @binding(10) var<storage, read_write> delta: array<vec4<f32>>;
// per workgroup: largest force residual, largest move, sum of force residuals, non-finite
@group(0) @binding(11) var<storage, read_write> partials: array<vec4<f32>>;
@group(0) @binding(12) var<storage, read_write> control: Control;
@group(0) @binding(13) var<storage, read_write> stats: array<StepStat>;
// ppd-chebyshev, per vertex: 4i: yᵏ (as d, before this iteration's update), 4i + 1: yᵏ⁻¹,
// 4i + 2: the checkpoint, 4i + 3: (its potential term now, at the checkpoint)
@group(0) @binding(14) var<storage, read_write> accel: array<vec4<f32>>;

// The indirect dispatch sizes of the iteration's kernels (entry 0: the per-vertex kernels,
// entry 1: the one-workgroup reductions, entries 2 and 3: the same for ppd-chebyshev's energy
// check, zero in the iterations without one), zero once the step has stopped: the iterations
// after the stop then cost the GPU nothing. Bound only where written (`begin_step`,
// `chebyshev_weight`, `check`), as a buffer may not be read as dispatch sizes where it is
// bound for writing.
@group(1) @binding(0) var<storage, read_write> dispatch: array<vec4<u32>, 4>;

var<workgroup> wg_done: u32;
var<workgroup> wg_a: array<vec4<f32>, 256>;

// ---- small linear algebra -------------------------------------------------------------

fn outer(a: vec3<f32>, b: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(a * b.x, a * b.y, a * b.z);
}

fn cols_scaled(m: mat3x3<f32>, d: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(m[0] * d.x, m[1] * d.y, m[2] * d.z);
}

// U diag(d) Vᵀ
fn recompose(u: mat3x3<f32>, d: vec3<f32>, v: mat3x3<f32>) -> mat3x3<f32> {
    return cols_scaled(u, d) * transpose(v);
}

// the inverse of a symmetric matrix (`Sym3::inverse`: cofactors over the determinant)
fn inverse_sym(a: mat3x3<f32>) -> mat3x3<f32> {
    let xx = a[0].x; let yy = a[1].y; let zz = a[2].z;
    let xy = a[1].x; let xz = a[2].x; let yz = a[2].y;
    let c_xx = yy * zz - yz * yz;
    let c_xy = xz * yz - xy * zz;
    let c_xz = xy * yz - xz * yy;
    let det = xx * c_xx + xy * c_xy + xz * c_xz;
    let inv = 1.0 / det;
    let i_yy = (xx * zz - xz * xz) * inv;
    let i_zz = (xx * yy - xy * xy) * inv;
    let i_yz = (xy * xz - xx * yz) * inv;
    return mat3x3<f32>(
        vec3<f32>(c_xx * inv, c_xy * inv, c_xz * inv),
        vec3<f32>(c_xy * inv, i_yy, i_yz),
        vec3<f32>(c_xz * inv, i_yz, i_zz),
    );
}

fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

// ---- positions -------------------------------------------------------------------------

// y_b − y_a, part by part
fn diff(a: u32, b: u32) -> vec3<f32> {
    let hi = positions[2u * b].xyz - positions[2u * a].xyz;
    let lo = positions[2u * b + 1u].xyz - positions[2u * a + 1u].xyz;
    let d = moves[2u * b].xyz - moves[2u * a].xyz;
    return hi + (lo + d);
}

// ---- 3×3 SVD (math::svd::svd3) -----------------------------------------------------------

struct Svd {
    u: mat3x3<f32>,
    sigma: vec3<f32>,
    v: mat3x3<f32>,
}

struct Rot {
    app: f32, aqq: f32, apq: f32, arp: f32, arq: f32, vp: vec3<f32>, vq: vec3<f32>,
}

fn jacobi_rotate(r: Rot, tolerance: f32) -> Rot {
    var o = r;
    let a = r.apq;
    if (abs(a) <= tolerance) {
        return o;
    }
    let theta = (r.aqq - r.app) / (2.0 * a);
    let h = sqrt(theta * theta + 1.0);
    let q = abs(theta) + h;
    let t = select(-1.0, 1.0, theta >= 0.0) / q;
    var c = 1.0;
    if (finite(h)) {
        c = sqrt(q / (2.0 * h));
    }
    let s = t * c;
    o.app = r.app - t * a;
    o.aqq = r.aqq + t * a;
    o.apq = 0.0;
    o.arp = c * r.arp - s * r.arq;
    o.arq = s * r.arp + c * r.arq;
    o.vp = r.vp * c - r.vq * s;
    o.vq = r.vp * s + r.vq * c;
    return o;
}

fn any_orthogonal(a: vec3<f32>) -> vec3<f32> {
    var helper = vec3<f32>(0.0, 1.0, 0.0);
    if (abs(a.x) < 0.6) {
        helper = vec3<f32>(1.0, 0.0, 0.0);
    }
    return normalize(helper - a * dot(a, helper));
}

fn svd3(f: mat3x3<f32>) -> Svd {
    var d0 = dot(f[0], f[0]);
    var d1 = dot(f[1], f[1]);
    var d2 = dot(f[2], f[2]);
    var a01 = dot(f[0], f[1]);
    var a02 = dot(f[0], f[2]);
    var a12 = dot(f[1], f[2]);
    var v0 = vec3<f32>(1.0, 0.0, 0.0);
    var v1 = vec3<f32>(0.0, 1.0, 0.0);
    var v2 = vec3<f32>(0.0, 0.0, 1.0);
    let tolerance = max((d0 + d1 + d2) * SVD_TOLERANCE, 1.17549435e-38);
    for (var sweep = 0u; sweep < MAX_SWEEPS; sweep++) {
        if (abs(a01) <= tolerance && abs(a02) <= tolerance && abs(a12) <= tolerance) {
            break;
        }
        var r = jacobi_rotate(Rot(d0, d1, a01, a02, a12, v0, v1), tolerance);
        d0 = r.app; d1 = r.aqq; a01 = r.apq; a02 = r.arp; a12 = r.arq; v0 = r.vp; v1 = r.vq;
        r = jacobi_rotate(Rot(d0, d2, a02, a01, a12, v0, v2), tolerance);
        d0 = r.app; d2 = r.aqq; a02 = r.apq; a01 = r.arp; a12 = r.arq; v0 = r.vp; v2 = r.vq;
        r = jacobi_rotate(Rot(d1, d2, a12, a01, a02, v1, v2), tolerance);
        d1 = r.app; d2 = r.aqq; a12 = r.apq; a01 = r.arp; a02 = r.arq; v1 = r.vp; v2 = r.vq;
    }
    if (d0 < d1) {
        let t = d0; d0 = d1; d1 = t;
        let w = v0; v0 = v1; v1 = w;
    }
    if (d1 < d2) {
        let t = d1; d1 = d2; d2 = t;
        let w = v1; v1 = v2; v2 = w;
    }
    if (d0 < d1) {
        let w = v0; v0 = v1; v1 = w;
    }
    v2 = cross(v0, v1);
    let b0 = f * v0;
    let b1 = f * v1;
    let b2 = f * v2;
    let b01 = cross(b0, b1);
    let s0 = length(b0);
    let n01 = length(b01);
    var u0: vec3<f32>;
    var u1: vec3<f32>;
    var u2: vec3<f32>;
    if (s0 > 1e-18 && s0 < 1e18 && n01 > 1e-6 * s0 * s0) {
        u0 = b0 * (1.0 / s0);
        u2 = b01 * (1.0 / n01);
        u1 = cross(u2, u0);
    } else {
        u0 = vec3<f32>(1.0, 0.0, 0.0);
        if (s0 > 1e-30) {
            u0 = b0 * (1.0 / s0);
        }
        let b1p = b1 - u0 * dot(u0, b1);
        let s1 = length(b1p);
        if (s1 > 1e-6 * max(s0, 1.17549435e-38)) {
            u1 = b1p * (1.0 / s1);
        } else {
            u1 = any_orthogonal(u0);
        }
        u2 = cross(u0, u1);
    }
    return Svd(
        mat3x3<f32>(u0, u1, u2),
        vec3<f32>(s0, dot(u1, b1), dot(u2, b2)),
        mat3x3<f32>(v0, v1, v2),
    );
}

// ---- materials (material::*) ----------------------------------------------------------

fn power(x: f32, e: i32) -> f32 {
    switch e {
        case 2: { return x * x; }
        case 3: { return x * (x * x); }
        case 4: { return (x * x) * (x * x); }
        case -2: { return 1.0 / (x * x); }
        case -3: { return 1.0 / (x * (x * x)); }
        case -4: { return 1.0 / ((x * x) * (x * x)); }
        default: {
            // x^e by squaring (e of either sign)
            var base = x;
            var k = abs(e);
            var result = 1.0;
            loop {
                if (k == 0) { break; }
                if ((k & 1) == 1) { result = result * base; }
                base = base * base;
                k = k >> 1u;
            }
            return select(result, 1.0 / result, e < 0);
        }
    }
}

fn pow3(v: vec3<f32>, e: i32) -> vec3<f32> {
    return vec3<f32>(power(v.x, e), power(v.y, e), power(v.z, e));
}

struct Split {
    plus: vec3<f32>,
    minus: vec3<f32>,
}

fn split_stress(m: Membrane, s: vec3<f32>) -> Split {
    let s0 = m.values.x;
    let s1 = m.values.y;
    switch m.kind.x {
        case 0: {
            let j = s.x * s.y * s.z;
            let inv = 1.0 / s;
            return Split(2.0 * s0 * s + 2.0 * s1 * j * j * inv, -2.0 * (s0 + s1 * j) * inv);
        }
        case 1: {
            let n = m.kind.y;
            let nf = f32(n);
            return Split(s0 / nf * pow3(s, n), -s0 / nf * pow3(s, -n));
        }
        default: {
            let sum_sq = dot(s, s);
            return Split(s0 * s * s * s + 0.5 * s1 * sum_sq * s, -s0 * s - 1.5 * s1 * s);
        }
    }
}

fn principal_stiffness(m: Membrane, s: vec3<f32>) -> vec3<f32> {
    let s0 = m.values.x;
    let s1 = m.values.y;
    switch m.kind.x {
        case 0: {
            let j = s.x * s.y * s.z;
            let inv2 = 1.0 / (s * s);
            return vec3<f32>(2.0 * s0) + (2.0 * s0 + 2.0 * s1 * j * j) * inv2;
        }
        case 1: {
            let n = m.kind.y;
            return s0 * (pow3(s, n - 1) + pow3(s, -n - 1));
        }
        default: {
            let tr_e = 0.5 * (dot(s, s) - 3.0);
            let sq = s * s;
            return s0 * (3.0 * sq - vec3<f32>(1.0)) + s1 * (vec3<f32>(tr_e) + sq);
        }
    }
}

// ---- pass A (kernels::evaluate without energy or Hessian data) --------------------------

// What pass A sums over the 1-ring before the SVD (the first half of `kernels::evaluate`).
struct Deformation {
    m_bonds: mat3x3<f32>,
    s: mat3x3<f32>,
    e_sum: vec3<f32>,
    fan_difference: vec3<f32>,
    normal: vec3<f32>,
    has_normal: bool,
    inv_normal_length: f32,
    f: mat3x3<f32>,
}

fn deformation(i: u32) -> Deformation {
    let c = vertices[i];
    var m_bonds = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    var s = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    var e_sum = vec3<f32>(0.0);
    for (var k = c.ranges.x; k < c.ranges.y; k++) {
        let b = bonds[k];
        let e = diff(i, b.other.x);
        let w = b.rest.w;
        let we = e * w;
        m_bonds += outer(we, b.rest.xyz);
        s += outer(e, e) * w;
        e_sum += we;
    }
    var normal_sum = vec3<f32>(0.0);
    var fan_difference = vec3<f32>(0.0);
    for (var k = c.ranges.z; k < c.ranges.w; k++) {
        let ab = fans[k];
        let ea = diff(i, ab.x);
        let eb = diff(i, ab.y);
        normal_sum += cross(ea, eb);
        fan_difference += ea - eb;
    }
    let normal_length = length(normal_sum);
    let has_normal = normal_length > 1e-30;
    let inv_normal_length = 1.0 / normal_length;
    let rest_normal = c.rest_normal.xyz;
    let kinv = c.kinv;
    let w_perp = c.rest_normal.w;
    var normal = rest_normal;
    if (has_normal) {
        normal = normal_sum * inv_normal_length;
    } else {
        let fit = m_bonds * kinv * rest_normal;
        let l = length(fit);
        if (l > 0.0 && finite(l)) {
            normal = fit / l;
        }
    }
    let m = m_bonds + outer(normal, rest_normal * w_perp);
    return Deformation(
        m_bonds, s, e_sum, fan_difference, normal, has_normal, inv_normal_length, m * kinv,
    );
}

fn vertex_terms(i: u32) -> Terms {
    let c = vertices[i];
    let g = deformation(i);
    let m_bonds = g.m_bonds;
    let s = g.s;
    let e_sum = g.e_sum;
    let fan_difference = g.fan_difference;
    let normal = g.normal;
    let has_normal = g.has_normal;
    let inv_normal_length = g.inv_normal_length;
    let rest_normal = c.rest_normal.xyz;
    let kinv = c.kinv;
    let w_perp = c.rest_normal.w;
    let mc = membranes[c.flags.x];
    let svd = svd3(g.f);
    let clamped = clamp(svd.sigma, vec3<f32>(mc.values.z), vec3<f32>(mc.values.w));
    let split = split_stress(mc, clamped);
    let p_hat = split.plus + split.minus;
    let volume = c.load.w;
    let inv_sigma = 1.0 / clamped;
    let finv = cols_scaled(svd.v, inv_sigma) * transpose(svd.u);
    let finv_t = transpose(finv);
    var stress_m = recompose(svd.u, p_hat * volume, svd.v);
    let stiffness = max(split.plus * inv_sigma, principal_stiffness(mc, clamped));
    var block = recompose(svd.u, stiffness * c.bond_sum.w, svd.u);
    var direct_self = vec3<f32>(0.0);
    var residual_matrix = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    var residual_block = residual_matrix;
    let beta = c.scalars.y;
    let gamma = c.scalars.z;
    if (beta > 0.0 || gamma > 0.0) {
        let two_gamma = 2.0 * gamma;
        let two_split = 2.0 * (beta - gamma);
        let finv_t_n = finv_t * rest_normal;
        let d = finv_t * two_gamma + outer(finv_t_n, rest_normal * two_split);
        let cc = (transpose(finv) * finv) * two_gamma + outer(finv_t_n, finv_t_n) * two_split;
        let x = finv * s - transpose(m_bonds);
        stress_m -= d * x * finv_t;
        direct_self = -(d * (finv * e_sum - c.bond_sum.xyz));
        block += cc;
        residual_matrix = d;
        residual_block = cc;
    }
    let stress = stress_m * kinv;
    let normal_stress = stress * (rest_normal * w_perp);
    var normal_gradient = vec3<f32>(0.0);
    if (has_normal) {
        normal_gradient = (normal_stress - normal * dot(normal, normal_stress)) * inv_normal_length;
    }
    let self_gradient = -(stress * c.bond_sum.xyz) + direct_self + cross(fan_difference, normal_gradient);
    return Terms(
        residual_matrix - stress,
        residual_block,
        block,
        vec4<f32>(normal_gradient, 0.0),
        vec4<f32>(self_gradient, 0.0),
    );
}

// ---- energy (kernels::evaluate's W_i, material::*::energy_density) ----------------------

fn a_n(x: f32, n: i32) -> f32 {
    let nf = f32(n);
    return ((power(x, n + 1) - 1.0) / (nf + 1.0) + (power(x, 1 - n) - 1.0) / (nf - 1.0)) / nf;
}

fn energy_density(m: Membrane, s: vec3<f32>) -> f32 {
    let s0 = m.values.x;
    let s1 = m.values.y;
    switch m.kind.x {
        case 0: {
            let j = s.x * s.y * s.z;
            return s0 * (dot(s, s) - 3.0 - log(j * j)) + s1 * (j - 1.0) * (j - 1.0);
        }
        case 1: {
            let n = m.kind.y;
            return s0 * (a_n(s.x, n) + a_n(s.y, n) + a_n(s.z, n));
        }
        default: {
            let e = (s * s - vec3<f32>(1.0)) * 0.5;
            let t = e.x + e.y + e.z;
            return s0 * dot(e, e) + 0.5 * s1 * t * t;
        }
    }
}

// W_i: the stretching energy with the clamp's first-order continuation, and the bending and
// hourglass measure Σ ω r̃ᵀ W̄ r̃
fn vertex_energy(i: u32) -> f32 {
    let c = vertices[i];
    let g = deformation(i);
    let mc = membranes[c.flags.x];
    let svd = svd3(g.f);
    let clamped = clamp(svd.sigma, vec3<f32>(mc.values.z), vec3<f32>(mc.values.w));
    let split = split_stress(mc, clamped);
    let p_hat = split.plus + split.minus;
    var energy = c.load.w * (energy_density(mc, clamped) + dot(p_hat, svd.sigma - clamped));
    let beta = c.scalars.y;
    let gamma = c.scalars.z;
    if (beta > 0.0 || gamma > 0.0) {
        let finv = cols_scaled(svd.v, 1.0 / clamped) * transpose(svd.u);
        let n = c.rest_normal.xyz;
        for (var k = c.ranges.x; k < c.ranges.y; k++) {
            let b = bonds[k];
            let r = finv * diff(i, b.other.x) - b.rest.xyz;
            let rn = dot(r, n);
            // r̃ᵀ W̄ r̃ = γ |r̃|² + (β − γ)(n̄·r̃)²
            energy += b.rest.w * (gamma * dot(r, r) + (beta - gamma) * rn * rn);
        }
    }
    return energy;
}

// Vertex i's share of the incremental potential `G = Σ ½ m ‖y − ỹ‖² + h² Σ W_i`
fn potential_term(i: u32) -> f32 {
    var inertia = 0.0;
    if (vertices[i].flags.y == 0u) {
        let r = moves[2u * i].xyz - moves[2u * i + 1u].xyz;
        inertia = 0.5 * vertices[i].scalars.x * dot(r, r);
    }
    return inertia + params.h2 * vertex_energy(i);
}

// ---- pass B (gather_gradient, residual_and_block, relative_residual) --------------------

struct PassB {
    r: vec3<f32>,
    dinv: mat3x3<f32>,
    force: f32,
}

fn wing_difference(i: u32, plus: u32, minus: u32) -> vec3<f32> {
    let p = select(plus, i, plus == NO_VERTEX);
    let q = select(minus, i, minus == NO_VERTEX);
    return diff(q, p);
}

fn pass_b_at(j: u32) -> PassB {
    let c = vertices[j];
    var gradient = terms[j].self_gradient.xyz;
    var weight_sum = 0.0;
    var diagonal = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    for (var k = c.ranges.x; k < c.ranges.y; k++) {
        let b = bonds[k];
        let i = b.other.x;
        let w = bitcast<f32>(b.other.y);
        let t = terms[i];
        gradient += (t.bond_matrix * b.rest.xyz + t.residual_block * diff(i, j)) * w;
        gradient += cross(wing_difference(i, b.other.z, b.other.w), t.normal_gradient.xyz);
        weight_sum += b.rest.w;
        diagonal += t.block * w;
    }
    diagonal += terms[j].block * weight_sum;
    let mass = c.scalars.x;
    let h2 = params.h2;
    let r = (moves[2u * j + 1u].xyz - moves[2u * j].xyz) * mass - gradient * h2;
    let id = mat3x3<f32>(vec3<f32>(mass, 0.0, 0.0), vec3<f32>(0.0, mass, 0.0), vec3<f32>(0.0, 0.0, mass));
    let block = id + diagonal * h2;
    let force = length(r) / (h2 * mass * STANDARD_GRAVITY);
    return PassB(r, inverse_sym(block), force);
}

// ---- reductions --------------------------------------------------------------------------

// (max, max, sum, max) of two partials, or with `sums` the sum of each
fn combine(a: vec4<f32>, b: vec4<f32>, sums: bool) -> vec4<f32> {
    if (sums) {
        return a + b;
    }
    return vec4<f32>(max(a.x, b.x), max(a.y, b.y), a.z + b.z, max(a.w, b.w));
}

// wg_a[lid] holds this thread's (max, max, sum, non-finite); reduced into partials[group]
fn reduce_workgroup(lid: u32, group: u32) {
    reduce_workgroup_with(lid, group, false);
}

fn reduce_workgroup_with(lid: u32, group: u32, sums: bool) {
    workgroupBarrier();
    for (var width = WG / 2u; width > 0u; width = width / 2u) {
        if (lid < width) {
            wg_a[lid] = combine(wg_a[lid], wg_a[lid + width], sums);
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[group] = wg_a[0];
    }
}

fn load_done(lid: u32) -> u32 {
    if (lid == 0u) {
        wg_done = control.done;
    }
    return workgroupUniformLoad(&wg_done);
}

// all partials reduced in a fixed order by one workgroup of 256 threads
fn reduce_partials(lid: u32) -> vec4<f32> {
    return reduce_partials_with(lid, false);
}

fn reduce_partials_with(lid: u32, sums: bool) -> vec4<f32> {
    var acc = vec4<f32>(0.0);
    for (var g = lid; g < params.workgroups; g += 256u) {
        acc = combine(acc, partials[g], sums);
    }
    wg_a[lid] = acc;
    workgroupBarrier();
    for (var width = 128u; width > 0u; width = width / 2u) {
        if (lid < width) {
            wg_a[lid] = combine(wg_a[lid], wg_a[lid + width], sums);
        }
        workgroupBarrier();
    }
    return wg_a[0];
}

fn bad(x: f32) -> f32 {
    return select(1.0, 0.0, finite(x));
}

// ---- entry points -------------------------------------------------------------------------

// A step begins: nothing stopped, no iteration yet.
@compute @workgroup_size(1)
fn begin_step() {
    dispatch[0] = vec4<u32>(params.workgroups, 1u, 1u, 0u);
    dispatch[1] = vec4<u32>(1u, 1u, 1u, 0u);
    dispatch[2] = vec4<u32>(0u, 1u, 1u, 0u);
    dispatch[3] = vec4<u32>(0u, 1u, 1u, 0u);
    control.done = 0u;
    control.iterations = 0u;
    control.force = 0.0;
    control.moved = 0.0;
    // Acceleration::begin_step
    control.omega = 1.0;
    control.rho = params.chebyshev_rho;
    control.count = 0u;
    control.since_check = 0u;
    control.has_older = 0u;
    control.rollbacks = 0u;
    control.accept = 0u;
}

// ppd-chebyshev's step start: the checkpoint is y⁰, with its potential terms.
@compute @workgroup_size(64)
fn begin_chebyshev(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.n) {
        return;
    }
    accel[4u * i + 2u] = moves[2u * i];
    let e = potential_term(i);
    accel[4u * i + 3u] = vec4<f32>(e, e, 0.0, 0.0);
}

// Predictor ỹ = x + v h + (g + f/m) h² (kinematic vertices: their prescribed position), and
// y⁰ = ỹ.
@compute @workgroup_size(64)
fn predict(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.n) {
        return;
    }
    let c = vertices[i];
    var p: vec3<f32>;
    if (c.flags.y != 0u) {
        let hi = kinematic_target[2u * i].xyz - positions[2u * i].xyz;
        p = hi + (kinematic_target[2u * i + 1u].xyz - positions[2u * i + 1u].xyz);
    } else {
        p = velocities[i].xyz * params.h + (params.gravity.xyz + c.load.xyz) * params.h2;
    }
    moves[2u * i] = vec4<f32>(p, 0.0);
    moves[2u * i + 1u] = vec4<f32>(p, 0.0);
}

// Pass A: in the iterations (dispatched with zero workgroups once the step has stopped, as are
// pass B, `gather_force` and pass C, so none of them looks at `control.done`) and at the
// step's final iterate.
@compute @workgroup_size(64)
fn pass_a(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i < params.n) {
        terms[i] = vertex_terms(i);
    }
}

@compute @workgroup_size(64)
fn pass_b(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) group: vec3<u32>,
) {
    let j = gid.x;
    var force = 0.0;
    if (j < params.n) {
        var d = vec4<f32>(0.0);
        if (vertices[j].flags.y == 0u) {
            let b = pass_b_at(j);
            let dj = b.dinv * b.r;
            d = vec4<f32>(dj, dot(dj, b.r));
            force = b.force;
        }
        delta[j] = d;
    }
    wg_a[lid] = vec4<f32>(select(force, 0.0, !finite(force)), 0.0, 0.0, bad(force));
    reduce_workgroup(lid, group.x);
}

@compute @workgroup_size(64)
fn pass_c(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) group: vec3<u32>,
) {
    let j = gid.x;
    var moved = 0.0;
    var non_finite = 0.0;
    if (j < params.n && params.method == 1u) {
        accel[4u * j] = moves[2u * j]; // yᵏ, before the update
    }
    if (j < params.n && vertices[j].flags.y == 0u) {
        let c = vertices[j];
        let dj = delta[j];
        var alpha = 1.0;
        if (params.step_length != 0u) {
            // (H Δ)_j = m_j Δ_j + h² Σ_i (ω_ij B_i + ω_ji B_j)(Δ_j − Δ_i)
            var sum = vec3<f32>(0.0);
            var own = vec3<f32>(0.0);
            for (var k = c.ranges.x; k < c.ranges.y; k++) {
                let b = bonds[k];
                let i = b.other.x;
                let dd = dj.xyz - delta[i].xyz;
                sum += terms[i].block * (dd * bitcast<f32>(b.other.y));
                own += dd * b.rest.w;
            }
            sum += terms[j].block * own;
            let product = dj.xyz * c.scalars.x + sum * params.h2;
            let numerator = dj.w;
            let denominator = dot(dj.xyz, product);
            if (denominator > 1e-12 * abs(numerator) && denominator > 0.0) {
                alpha = clamp(numerator / denominator, 0.0, 1.0);
            }
        }
        let s = dj.xyz * alpha;
        moves[2u * j] = vec4<f32>(moves[2u * j].xyz + s, 0.0);
        moved = length(s);
        non_finite = bad(moved);
    }
    wg_a[lid] = vec4<f32>(0.0, select(moved, 0.0, non_finite != 0.0), 0.0, non_finite);
    reduce_workgroup(lid, group.x);
}

// After pass B: the iteration's force residual (its partials, x), before pass C reuses them.
@compute @workgroup_size(256)
fn gather_force(@builtin(local_invocation_index) lid: u32) {
    let total = reduce_partials(lid);
    if (lid == 0u) {
        control.force = total.x;
        control.diverged = select(0u, 1u, total.w > 0.0);
    }
}

// After pass C: the largest move (its partials, y); the iteration judged as `Solver::step`
// judges it.
@compute @workgroup_size(256)
fn check(@builtin(local_invocation_index) lid: u32) {
    if (load_done(lid) != 0u) {
        return;
    }
    let total = reduce_partials(lid);
    if (lid == 0u) {
        control.moved = total.y;
        control.iterations = control.iterations + 1u;
        if (total.w > 0.0) {
            control.diverged = 1u;
        }
        control.has_older = 1u;
        if (control.diverged != 0u || control.force <= params.force_tolerance || total.y < params.tolerance) {
            control.done = select(1u, 2u, control.diverged == 0u);
            for (var k = 0u; k < 4u; k++) {
                dispatch[k] = vec4<u32>(0u, 1u, 1u, 0u);
            }
        }
    }
}

// ---- ppd-chebyshev (Solver::chebyshev_or_descent_iteration, Acceleration::next_omega,
// Solver::energy_check), after pass C's plain update ŷᵏ⁺¹ --------------------------------

// ω of the iteration, and whether it checks the energy (the sizes of its kernels).
@compute @workgroup_size(1)
fn chebyshev_weight() {
    if (control.done != 0u) {
        return;
    }
    let k = control.count;
    control.count = k + 1u;
    let rho2 = control.rho * control.rho;
    if (k < params.chebyshev_delay) {
        control.omega = 1.0;
    } else if (k == params.chebyshev_delay) {
        control.omega = 2.0 / (2.0 - rho2);
    } else {
        control.omega = 4.0 / (4.0 - rho2 * control.omega);
    }
    control.since_check = control.since_check + 1u;
    let due = control.since_check >= CHECK_INTERVAL;
    if (due) {
        control.since_check = 0u;
    }
    dispatch[2] = vec4<u32>(select(0u, params.workgroups, due), 1u, 1u, 0u);
    dispatch[3] = vec4<u32>(select(0u, 1u, due), 1u, 1u, 0u);
}

// yᵏ⁺¹ = ω (ŷᵏ⁺¹ − yᵏ⁻¹) + yᵏ⁻¹
@compute @workgroup_size(64)
fn chebyshev_apply(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    if (j >= params.n || control.omega == 1.0 || control.has_older == 0u) {
        return;
    }
    let older = accel[4u * j + 1u].xyz;
    moves[2u * j] = vec4<f32>(older + (moves[2u * j].xyz - older) * control.omega, 0.0);
}

// The energy check: each vertex's potential term now against the checkpoint's (partials:
// z = Σ change, w = Σ magnitudes).
@compute @workgroup_size(64)
fn energy_change(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) group: vec3<u32>,
) {
    let j = gid.x;
    var change = vec4<f32>(0.0);
    if (j < params.n) {
        let e = potential_term(j);
        let e_cp = accel[4u * j + 3u].y;
        accel[4u * j + 3u] = vec4<f32>(e, e_cp, 0.0, 0.0);
        change = vec4<f32>(0.0, 0.0, e - e_cp, abs(e) + abs(e_cp));
    }
    wg_a[lid] = change;
    reduce_workgroup_with(lid, group.x, true);
}

// Accept the iterate as the checkpoint if G did not rise (beyond f32's rounding), else roll
// back to the checkpoint with ρ reduced and the sequence restarted.
@compute @workgroup_size(256)
fn energy_decide(@builtin(local_invocation_index) lid: u32) {
    let total = reduce_partials_with(lid, true);
    if (lid == 0u) {
        if (total.z <= ENERGY_SLACK * total.w) {
            control.accept = 1u;
        } else {
            control.accept = 0u;
            control.rollbacks = control.rollbacks + 1u;
            control.count = 0u;
            control.rho = control.rho * 0.9;
        }
    }
}

@compute @workgroup_size(64)
fn energy_commit(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    if (j >= params.n) {
        return;
    }
    if (control.accept != 0u) {
        accel[4u * j + 2u] = moves[2u * j];
        let e = accel[4u * j + 3u].x;
        accel[4u * j + 3u] = vec4<f32>(e, e, 0.0, 0.0);
    } else {
        moves[2u * j] = accel[4u * j + 2u];
    }
}

// The iteration's move from yᵏ (partials, y), and yᵏ becomes yᵏ⁻¹.
@compute @workgroup_size(64)
fn chebyshev_finish(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) group: vec3<u32>,
) {
    let j = gid.x;
    var moved = 0.0;
    if (j < params.n) {
        let before = accel[4u * j];
        moved = length(moves[2u * j].xyz - before.xyz);
        accel[4u * j + 1u] = before;
    }
    let non_finite = bad(moved);
    wg_a[lid] = vec4<f32>(0.0, select(moved, 0.0, non_finite != 0.0), 0.0, non_finite);
    reduce_workgroup(lid, group.x);
}

// The step's force residual at its final iterate (pass B's measure, no update).
@compute @workgroup_size(64)
fn measure(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) group: vec3<u32>,
) {
    let j = gid.x;
    var force = 0.0;
    if (j < params.n && vertices[j].flags.y == 0u) {
        force = pass_b_at(j).force;
    }
    let ok = finite(force);
    wg_a[lid] = vec4<f32>(select(0.0, force, ok), 0.0, select(0.0, force, ok), bad(force));
    reduce_workgroup(lid, group.x);
}

@compute @workgroup_size(256)
fn finish(@builtin(local_invocation_index) lid: u32) {
    let total = reduce_partials(lid);
    if (lid == 0u) {
        let k = control.step;
        var s: StepStat;
        s.iterations = control.iterations;
        // done = 2: stopped by the tolerance (1: diverged, 0: the cap)
        s.at_cap = select(1u, 0u, control.done == 2u);
        s.diverged = select(0u, 1u, control.diverged != 0u || total.w > 0.0);
        s.rollbacks = control.rollbacks;
        s.worst = total.x;
        s.mean = total.z / params.free_count;
        s.moved = control.moved;
        stats[k] = s;
        control.step = k + 1u;
    }
}

// The step's end: v = (y − x)/h, x ← y (a two-sum into hi + lo; kinematic vertices: their
// target), d = 0.
@compute @workgroup_size(64)
fn end_step(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.n) {
        return;
    }
    let d = moves[2u * i].xyz;
    velocities[i] = vec4<f32>(d / params.h, 0.0);
    moves[2u * i] = vec4<f32>(0.0);
    if (vertices[i].flags.y != 0u) {
        positions[2u * i] = kinematic_target[2u * i];
        positions[2u * i + 1u] = kinematic_target[2u * i + 1u];
        return;
    }
    let hi = positions[2u * i].xyz;
    let lo = positions[2u * i + 1u].xyz;
    let s = hi + d;
    let bb = s - hi;
    let err = (hi - (s - bb)) + (d - bb);
    let l = lo + err;
    let top = s + l;
    positions[2u * i] = vec4<f32>(top, 0.0);
    positions[2u * i + 1u] = vec4<f32>(l - (top - s), 0.0);
}
