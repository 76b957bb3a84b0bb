//! The wgpu device: which adapter runs the kernels.

use wgpu::{Adapter, AdapterInfo, Backends, DeviceType};

/// Which adapter to take.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// A hardware GPU (discrete first); CPU adapters are never taken.
    Hardware,
    /// The first adapter whose name contains this (case-insensitive), CPU adapters included
    /// (`--gpu-adapter llvmpipe`: Mesa's lavapipe).
    Named(String),
    /// A hardware adapter where there is one, else any (the tests).
    Any,
}

impl AdapterChoice {
    /// `--gpu-adapter NAME` or, without it, `PERICLOTH_GPU_ADAPTER`; else a hardware adapter.
    pub fn from_name(name: Option<&str>) -> AdapterChoice {
        let env = std::env::var("PERICLOTH_GPU_ADAPTER").ok();
        match name.map(str::to_string).or(env).filter(|n| !n.is_empty()) {
            Some(n) => AdapterChoice::Named(n),
            None => AdapterChoice::Hardware,
        }
    }
}

/// A device and its queue on the chosen adapter.
pub struct GpuContext {
    /// The device the buffers and kernels live on.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What was taken (name, type, driver backend).
    pub info: AdapterInfo,
}

/// `name (type, backend)` of an adapter.
fn describe(info: &AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.device_type, info.backend)
}

/// Whether an adapter is a hardware GPU.
fn is_hardware(info: &AdapterInfo) -> bool {
    matches!(
        info.device_type,
        DeviceType::DiscreteGpu | DeviceType::IntegratedGpu | DeviceType::VirtualGpu
    )
}

impl GpuContext {
    /// Opens the adapter of `choice`; the error says what is missing (no driver, no hardware
    /// adapter, no adapter of that name) and lists what there is.
    pub fn new(choice: &AdapterChoice) -> Result<GpuContext, String> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: Backends::VULKAN | Backends::METAL | Backends::DX12,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapters: Vec<Adapter> = pollster::block_on(
            instance.enumerate_adapters(Backends::VULKAN | Backends::METAL | Backends::DX12),
        );
        if adapters.is_empty() {
            return Err(
                "no GPU adapter: no Vulkan, Metal or DX12 driver was found (on Debian, \
                        `apt-get install mesa-vulkan-drivers` gives lavapipe, a CPU driver, to \
                        run with --gpu-adapter llvmpipe)"
                    .into(),
            );
        }
        let listed = adapters
            .iter()
            .map(|a| describe(&a.get_info()))
            .collect::<Vec<_>>()
            .join("; ");
        let rank = |a: &Adapter| match a.get_info().device_type {
            DeviceType::DiscreteGpu => 0,
            DeviceType::IntegratedGpu => 1,
            DeviceType::VirtualGpu => 2,
            _ => 3,
        };
        let hardware = adapters
            .iter()
            .filter(|a| is_hardware(&a.get_info()))
            .min_by_key(|a| rank(a));
        let adapter = match choice {
            AdapterChoice::Hardware => hardware.ok_or_else(|| {
                format!(
                    "no hardware GPU adapter (found: {listed}); a CPU adapter runs only when \
                     named: --gpu-adapter NAME or PERICLOTH_GPU_ADAPTER=NAME"
                )
            })?,
            AdapterChoice::Named(name) => {
                let lower = name.to_lowercase();
                adapters
                    .iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&lower))
                    .ok_or_else(|| format!("no GPU adapter named {name:?} (found: {listed})"))?
            }
            AdapterChoice::Any => hardware.unwrap_or(&adapters[0]),
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        if limits.max_storage_buffers_per_shader_stage < super::solver::STORAGE_BUFFERS {
            return Err(format!(
                "GPU adapter {} allows {} storage buffers per shader stage; the kernels bind {}",
                describe(&info),
                limits.max_storage_buffers_per_shader_stage,
                super::solver::STORAGE_BUFFERS
            ));
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("pericloth"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            ..Default::default()
        }))
        .map_err(|e| format!("GPU adapter {}: no device: {e}", describe(&info)))?;
        Ok(GpuContext {
            device,
            queue,
            info,
        })
    }

    /// `name (type, backend)` of the adapter taken.
    pub fn adapter(&self) -> String {
        describe(&self.info)
    }

    /// Whether the adapter taken is a hardware GPU.
    pub fn is_hardware(&self) -> bool {
        is_hardware(&self.info)
    }
}
