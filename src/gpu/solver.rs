//! `GpuSolver`: `ppd`'s (and `ppd-chebyshev`'s) step on the device (module docs of
//! [`super`], kernels in `ppd.wgsl`).
//!
//! A step is one compute pass: `begin_step`, `predict`, then `solver.max_iterations` times pass A,
//! pass B, `gather_force` (the iteration's force residual), pass C and `check` (the stop, as
//! `Solver::step` judges it: the force tolerance or the move tolerance), then pass A and
//! (`ppd-chebyshev`: after pass C, `chebyshev_weight`, `chebyshev_apply`, the energy check
//! every 8 iterations — `energy_change`, `energy_decide`, `energy_commit` — and
//! `chebyshev_finish`, as `Solver::chebyshev_or_descent_iteration`), then pass A and
//! `measure` at the final iterate (the step's reported force residual), `finish` (its
//! statistics) and `end_step` (velocities, positions). Once a step has stopped, the remaining
//! iterations' kernels are dispatched with zero workgroups (indirect dispatch sizes that
//! `check` sets). Nothing is read back until [`GpuSolver::advance`] has
//! recorded all its steps: then positions, velocities and every step's statistics come back in
//! one copy.

use super::context::GpuContext;
use super::layout::{self, Control, Params, StepStat, Terms, TERMS_BYTES};
use crate::math::{Real, Vec3};
use crate::model::{Model, State};
use crate::solver::{SolverMethod, StepReport, StepTimings};
use std::time::Instant;
use wgpu::util::DeviceExt;
use wgpu::{BufferUsages, ShaderStages};

/// Storage buffers the kernels bind (`ppd.wgsl`, bindings 1–14).
pub const STORAGE_BUFFERS: u32 = 14;
/// Threads per workgroup of the per-vertex kernels (`WG` in `ppd.wgsl`).
const WORKGROUP: u32 = 64;
/// Steps recorded between two read-backs at most (the statistics buffer's length).
const MAX_BATCH: usize = 1024;

struct Pipelines {
    begin_step: wgpu::ComputePipeline,
    predict: wgpu::ComputePipeline,
    pass_a: wgpu::ComputePipeline,
    pass_b: wgpu::ComputePipeline,
    gather_force: wgpu::ComputePipeline,
    pass_c: wgpu::ComputePipeline,
    check: wgpu::ComputePipeline,
    measure: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    end_step: wgpu::ComputePipeline,
    begin_chebyshev: wgpu::ComputePipeline,
    chebyshev_weight: wgpu::ComputePipeline,
    chebyshev_apply: wgpu::ComputePipeline,
    energy_change: wgpu::ComputePipeline,
    energy_decide: wgpu::ComputePipeline,
    energy_commit: wgpu::ComputePipeline,
    chebyshev_finish: wgpu::ComputePipeline,
}

/// What [`GpuSolver::probe`] read back.
pub struct Probe {
    /// Pass A's terms per vertex.
    pub terms: Vec<Terms>,
    /// Pass B's `Δ` (xyz) and `Δ·r` (w) per vertex.
    pub delta: Vec<[f32; 4]>,
    /// Each vertex's share of the incremental potential.
    pub potential: Vec<f32>,
}

/// The step of `ppd` or `ppd-chebyshev` on a GPU, its state resident there.
pub struct GpuSolver {
    ctx: GpuContext,
    pipelines: Pipelines,
    bind_group: wgpu::BindGroup,
    /// The iteration kernels' dispatch sizes (`ppd.wgsl`, group 1) and their bind group.
    dispatch: wgpu::Buffer,
    dispatch_group: wgpu::BindGroup,
    positions: wgpu::Buffer,
    moves: wgpu::Buffer,
    velocities: wgpu::Buffer,
    terms: wgpu::Buffer,
    delta: wgpu::Buffer,
    accel: wgpu::Buffer,
    kinematic_target: wgpu::Buffer,
    control: wgpu::Buffer,
    stats: wgpu::Buffer,
    readback: wgpu::Buffer,
    n: usize,
    workgroups: u32,
    max_iterations: usize,
    chebyshev: bool,
    time_step: Real,
    /// The positions the handles' motions start from (the initial state's).
    initial_positions: Vec<Vec3>,
    /// `ppd-chebyshev`'s energy-check rollbacks in each step of the last [`GpuSolver::advance`].
    rollbacks: Vec<usize>,
    /// The kinematic vertices' targets as last uploaded (`hi`, `lo` per vertex; free vertices
    /// zero).
    targets: Vec<[f32; 4]>,
}

/// The first `size` bytes of a mappable buffer, once the queue's work before it is done.
fn read_back(device: &wgpu::Device, buffer: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, String> {
    let slice = buffer.slice(0..size);
    let (sender, receiver) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = sender.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| format!("GPU: waiting for the device failed: {e}"))?;
    receiver
        .recv()
        .map_err(|e| format!("GPU: the read-back never came: {e}"))?
        .map_err(|e| format!("GPU: the read-back failed: {e}"))?;
    let data = slice
        .get_mapped_range()
        .map_err(|e| format!("GPU: the read-back could not be mapped: {e}"))?
        .to_vec();
    buffer.unmap();
    Ok(data)
}

fn storage(device: &wgpu::Device, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    // a binding may not be empty
    let pad = [0u8; 16];
    let contents = if bytes.is_empty() { &pad[..] } else { bytes };
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents,
        usage: BufferUsages::STORAGE | BufferUsages::COPY_DST | BufferUsages::COPY_SRC,
    })
}

fn zeroed(device: &wgpu::Device, label: &str, size: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage: BufferUsages::STORAGE | BufferUsages::COPY_DST | BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

impl GpuSolver {
    /// Uploads `model` and `initial` and builds the kernels; the caller has checked
    /// [`super::supported`].
    pub fn new(
        ctx: GpuContext,
        model: &Model,
        params: &crate::solver::SolverParams,
        initial: &State,
    ) -> Result<GpuSolver, String> {
        super::supported(model, params)?;
        let n = model.vertex_count();
        let workgroups = (n as u32).div_ceil(WORKGROUP).max(1);
        let device = &ctx.device;
        let h = params.time_step;
        let free = model.kinematic.iter().filter(|k| !**k).count().max(1);
        let chebyshev = params.method == SolverMethod::PpdChebyshev;
        let uniform = Params {
            n: n as u32,
            workgroups,
            step_length: params.step_length as u32,
            method: chebyshev as u32,
            h: h as f32,
            h2: (h * h) as f32,
            force_tolerance: params.force_tolerance as f32,
            tolerance: params.tolerance as f32,
            gravity: layout::vec4(model.gravity, 0.0),
            free_count: free as f32,
            chebyshev_delay: params.chebyshev_delay as u32,
            chebyshev_rho: params.chebyshev_rho as f32,
            pad: 0.0,
        };
        let params_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("params"),
            contents: bytemuck::bytes_of(&uniform),
            usage: BufferUsages::UNIFORM,
        });
        let vertices = storage(
            device,
            "vertices",
            bytemuck::cast_slice(&layout::vertices(model)),
        );
        let bonds = storage(device, "bonds", bytemuck::cast_slice(&layout::bonds(model)));
        let fans = storage(device, "fans", bytemuck::cast_slice(&model.fan_pairs));
        let membranes = storage(
            device,
            "membranes",
            bytemuck::cast_slice(&layout::membranes(model)),
        );
        let v4 = 16u64;
        let positions = zeroed(device, "positions", 2 * n as u64 * v4);
        let moves = zeroed(device, "moves", 2 * n as u64 * v4);
        let velocities = zeroed(device, "velocities", n as u64 * v4);
        let kinematic_target = zeroed(device, "kinematic_target", 2 * n as u64 * v4);
        let terms = zeroed(device, "terms", n as u64 * TERMS_BYTES);
        let delta = zeroed(device, "delta", n as u64 * v4);
        let partials = zeroed(device, "partials", workgroups as u64 * v4);
        let control = zeroed(device, "control", std::mem::size_of::<Control>() as u64);
        let stat_bytes = std::mem::size_of::<StepStat>() as u64;
        let stats = zeroed(device, "stats", MAX_BATCH as u64 * stat_bytes);
        let accel = zeroed(device, "accel", 4 * n as u64 * v4);
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: 3 * n as u64 * v4 + MAX_BATCH as u64 * stat_bytes,
            usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });

        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        for binding in 1..=STORAGE_BUFFERS {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding,
                visibility: ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: false },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("ppd"),
            entries: &entries,
        });
        // group 1: the iteration kernels' dispatch sizes, bound where they are written
        let dispatch = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("dispatch"),
            size: 64,
            usage: BufferUsages::STORAGE | BufferUsages::INDIRECT,
            mapped_at_creation: false,
        });
        let dispatch_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("dispatch"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                ..entries[1]
            }],
        });
        let dispatch_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("dispatch"),
            layout: &dispatch_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: dispatch.as_entire_binding(),
            }],
        });
        let buffers = [
            &params_buffer,
            &vertices,
            &bonds,
            &fans,
            &membranes,
            &positions,
            &moves,
            &velocities,
            &kinematic_target,
            &terms,
            &delta,
            &partials,
            &control,
            &stats,
            &accel,
        ];
        let bind_entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(k, b)| wgpu::BindGroupEntry {
                binding: k as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("ppd"),
            layout: &bind_layout,
            entries: &bind_entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("ppd"),
            bind_group_layouts: &[Some(&bind_layout)],
            immediate_size: 0,
        });
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("ppd.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("ppd.wgsl").into()),
        });
        let writer_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("ppd + dispatch"),
            bind_group_layouts: &[Some(&bind_layout), Some(&dispatch_layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &str| {
            let writes_dispatch = matches!(entry, "begin_step" | "check" | "chebyshev_weight");
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(if writes_dispatch {
                    &writer_layout
                } else {
                    &pipeline_layout
                }),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let pipelines = Pipelines {
            begin_step: pipeline("begin_step"),
            predict: pipeline("predict"),
            pass_a: pipeline("pass_a"),
            pass_b: pipeline("pass_b"),
            gather_force: pipeline("gather_force"),
            pass_c: pipeline("pass_c"),
            check: pipeline("check"),
            measure: pipeline("measure"),
            finish: pipeline("finish"),
            end_step: pipeline("end_step"),
            begin_chebyshev: pipeline("begin_chebyshev"),
            chebyshev_weight: pipeline("chebyshev_weight"),
            chebyshev_apply: pipeline("chebyshev_apply"),
            energy_change: pipeline("energy_change"),
            energy_decide: pipeline("energy_decide"),
            energy_commit: pipeline("energy_commit"),
            chebyshev_finish: pipeline("chebyshev_finish"),
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(format!("the GPU kernels did not build: {e}"));
        }
        let mut solver = GpuSolver {
            ctx,
            pipelines,
            bind_group,
            dispatch,
            dispatch_group,
            positions,
            moves,
            velocities,
            terms,
            delta,
            accel,
            kinematic_target,
            control,
            stats,
            readback,
            n,
            workgroups,
            max_iterations: params.max_iterations,
            chebyshev,
            time_step: h,
            initial_positions: initial.positions.clone(),
            targets: Vec::new(),
            rollbacks: Vec::new(),
        };
        solver.set_state(initial);
        Ok(solver)
    }

    /// `ppd-chebyshev`'s energy-check rollbacks in each step of the last `advance`.
    pub fn rollbacks(&self) -> &[usize] {
        &self.rollbacks
    }

    /// The adapter the kernels run on.
    pub fn adapter(&self) -> String {
        self.ctx.adapter()
    }

    /// Uploads positions and velocities (a resumed run's state).
    pub fn set_state(&mut self, state: &State) {
        let x = layout::split_all(&state.positions);
        let v: Vec<[f32; 4]> = state
            .velocities
            .iter()
            .map(|v| layout::vec4(*v, 0.0))
            .collect();
        let queue = &self.ctx.queue;
        queue.write_buffer(&self.positions, 0, bytemuck::cast_slice(&x));
        queue.write_buffer(&self.velocities, 0, bytemuck::cast_slice(&v));
    }

    /// Uploads the kinematic vertices' positions at `t` where they changed since the last
    /// upload.
    fn upload_targets(&mut self, model: &Model, t: Real) {
        let mut targets = vec![[0f32; 4]; 2 * self.n];
        for (v, target) in model.kinematic_targets(&self.initial_positions, t) {
            (targets[2 * v], targets[2 * v + 1]) = layout::split(target);
        }
        if targets != self.targets {
            let queue = &self.ctx.queue;
            queue.write_buffer(&self.kinematic_target, 0, bytemuck::cast_slice(&targets));
            self.targets = targets;
        }
    }

    /// Advances `state` by `steps` steps on the device and reads the result back once: the
    /// positions, velocities and time of `state`, and each step's report.
    pub fn advance(
        &mut self,
        model: &Model,
        state: &mut State,
        steps: usize,
    ) -> Result<Vec<StepReport>, String> {
        let mut reports = Vec::with_capacity(steps);
        self.rollbacks.clear();
        let mut left = steps;
        while left > 0 {
            let batch = left.min(MAX_BATCH);
            reports.extend(self.batch(model, state, batch)?);
            left -= batch;
        }
        Ok(reports)
    }

    fn batch(
        &mut self,
        model: &Model,
        state: &mut State,
        steps: usize,
    ) -> Result<Vec<StepReport>, String> {
        let clock = Instant::now();
        let queue = &self.ctx.queue;
        queue.write_buffer(&self.control, 0, bytemuck::bytes_of(&Control::default()));
        let h = self.time_step;
        for _ in 0..steps {
            let t1 = state.time + h;
            self.upload_targets(model, t1);
            let (device, queue) = (&self.ctx.device, &self.ctx.queue);
            let mut encoder = device.create_command_encoder(&Default::default());
            self.record_step(&mut encoder);
            queue.submit([encoder.finish()]);
            state.time = t1;
        }
        let (device, queue) = (&self.ctx.device, &self.ctx.queue);
        let v4 = 16u64;
        let n = self.n as u64;
        let stat_bytes = std::mem::size_of::<StepStat>() as u64;
        let mut encoder = device.create_command_encoder(&Default::default());
        encoder.copy_buffer_to_buffer(&self.positions, 0, &self.readback, 0, 2 * n * v4);
        encoder.copy_buffer_to_buffer(&self.velocities, 0, &self.readback, 2 * n * v4, n * v4);
        encoder.copy_buffer_to_buffer(
            &self.stats,
            0,
            &self.readback,
            3 * n * v4,
            steps as u64 * stat_bytes,
        );
        queue.submit([encoder.finish()]);
        let size = 3 * n * v4 + steps as u64 * stat_bytes;
        let data = read_back(device, &self.readback, size)?;
        let stats: Vec<StepStat>;
        {
            let floats: &[[f32; 4]] = bytemuck::cast_slice(&data[..(3 * n * v4) as usize]);
            for (j, p) in state.positions.iter_mut().enumerate() {
                let (hi, lo) = (floats[2 * j], floats[2 * j + 1]);
                *p = Vec3::new(hi[0] as Real, hi[1] as Real, hi[2] as Real)
                    + Vec3::new(lo[0] as Real, lo[1] as Real, lo[2] as Real);
            }
            for (j, v) in state.velocities.iter_mut().enumerate() {
                let q = floats[2 * self.n + j];
                *v = Vec3::new(q[0] as Real, q[1] as Real, q[2] as Real);
            }
            stats = bytemuck::cast_slice(&data[(3 * n * v4) as usize..]).to_vec();
        }
        let seconds = clock.elapsed().as_secs_f64() / steps as Real;
        let mut reports = Vec::with_capacity(steps);
        self.rollbacks
            .extend(stats.iter().map(|s| s.rollbacks as usize));
        for (k, s) in stats.iter().enumerate() {
            if s.diverged != 0 {
                return Err(format!(
                    "step {} of {steps} on the GPU diverged (a non-finite force or move)",
                    k + 1
                ));
            }
            reports.push(StepReport {
                iterations: s.iterations as usize,
                residual: s.moved as Real,
                force_residual: s.worst as Real,
                mean_force_residual: s.mean as Real,
                at_cap: s.at_cap != 0,
                timings: StepTimings {
                    global: seconds,
                    ..Default::default()
                },
                ..Default::default()
            });
        }
        Ok(reports)
    }

    /// Pass A and pass B at positions `y` with the predictor `predicted` (the kernel tests and
    /// diagnostics): every vertex's pass A terms, pass B's `Δ = D⁻¹ r` with `Δ·r`, and its
    /// share of the incremental potential, `½ m ‖y − ỹ‖² + h² W_i` (free vertices; kinematic:
    /// `h² W_i`). Leaves the solver at `y` (velocities unchanged).
    pub fn probe(&mut self, y: &[Vec3], predicted: &[Vec3]) -> Result<Probe, String> {
        let x = layout::split_all(y);
        let moves: Vec<[f32; 4]> = y
            .iter()
            .zip(predicted)
            .flat_map(|(p, q)| [[0.0; 4], layout::vec4(*q - *p, 0.0)])
            .collect();
        let (device, queue) = (&self.ctx.device, &self.ctx.queue);
        queue.write_buffer(&self.positions, 0, bytemuck::cast_slice(&x));
        queue.write_buffer(&self.moves, 0, bytemuck::cast_slice(&moves));
        queue.write_buffer(&self.control, 0, bytemuck::bytes_of(&Control::default()));
        let n = self.n as u64;
        let terms_bytes = n * TERMS_BYTES;
        let probe = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("probe"),
            size: terms_bytes + n * 16 + n * 64,
            usage: BufferUsages::MAP_READ | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            pass.set_bind_group(0, &self.bind_group, &[]);
            let p = &self.pipelines;
            for pipeline in [&p.pass_a, &p.pass_b, &p.begin_chebyshev] {
                pass.set_pipeline(pipeline);
                pass.dispatch_workgroups(self.workgroups, 1, 1);
            }
        }
        encoder.copy_buffer_to_buffer(&self.terms, 0, &probe, 0, terms_bytes);
        encoder.copy_buffer_to_buffer(&self.delta, 0, &probe, terms_bytes, n * 16);
        encoder.copy_buffer_to_buffer(&self.accel, 0, &probe, terms_bytes + n * 16, n * 64);
        queue.submit([encoder.finish()]);
        let data = read_back(device, &probe, terms_bytes + n * 16 + n * 64)?;
        let (t, d) = (terms_bytes as usize, (terms_bytes + n * 16) as usize);
        let accel: &[[f32; 4]] = bytemuck::cast_slice(&data[d..]);
        Ok(Probe {
            terms: bytemuck::cast_slice(&data[..t]).to_vec(),
            delta: bytemuck::cast_slice(&data[t..d]).to_vec(),
            potential: (0..self.n).map(|i| accel[4 * i + 3][0]).collect(),
        })
    }

    /// One whole step's kernels (module docs).
    fn record_step(&self, encoder: &mut wgpu::CommandEncoder) {
        let p = &self.pipelines;
        let mut pass = encoder.begin_compute_pass(&Default::default());
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.set_bind_group(1, &self.dispatch_group, &[]);
        let wg = self.workgroups;
        // offsets of the dispatch sizes (`dispatch` in ppd.wgsl)
        let (per_vertex, single, check_vertex, check_single) = (0, 16, 32, 48);
        pass.set_pipeline(&p.begin_step);
        pass.dispatch_workgroups(1, 1, 1);
        pass.set_pipeline(&p.predict);
        pass.dispatch_workgroups(wg, 1, 1);
        if self.chebyshev {
            pass.set_pipeline(&p.begin_chebyshev);
            pass.dispatch_workgroups(wg, 1, 1);
        }
        for _ in 0..self.max_iterations {
            // sized by `check`: nothing once the step has stopped
            for (pipeline, at) in [
                (&p.pass_a, per_vertex),
                (&p.pass_b, per_vertex),
                (&p.gather_force, single),
                (&p.pass_c, per_vertex),
            ] {
                pass.set_pipeline(pipeline);
                pass.dispatch_workgroups_indirect(&self.dispatch, at);
            }
            if self.chebyshev {
                pass.set_pipeline(&p.chebyshev_weight);
                pass.dispatch_workgroups(1, 1, 1);
                // the energy check's kernels are sized by `chebyshev_weight`: nothing in the
                // iterations without one
                for (pipeline, at) in [
                    (&p.chebyshev_apply, per_vertex),
                    (&p.energy_change, check_vertex),
                    (&p.energy_decide, check_single),
                    (&p.energy_commit, check_vertex),
                    (&p.chebyshev_finish, per_vertex),
                ] {
                    pass.set_pipeline(pipeline);
                    pass.dispatch_workgroups_indirect(&self.dispatch, at);
                }
            }
            pass.set_pipeline(&p.check);
            pass.dispatch_workgroups(1, 1, 1);
        }
        for (pipeline, groups) in [
            (&p.pass_a, wg),
            (&p.measure, wg),
            (&p.finish, 1),
            (&p.end_step, wg),
        ] {
            pass.set_pipeline(pipeline);
            pass.dispatch_workgroups(groups, 1, 1);
        }
    }
}
