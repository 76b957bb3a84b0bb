//! The GPU backend (`--backend gpu`, `solver.backend`; issue #11): the solver's step as WGSL
//! compute kernels through wgpu, data resident on the device between steps, one read-back per
//! output frame.
//!
//! - [`Backend`] and [`supported`] are always built, so a scene that names the GPU gets the
//!   same error on a build without the `gpu` feature as on one whose device cannot run it.
//! - With the `gpu` feature: `context` (adapter choice: a hardware adapter, or one named —
//!   CPU adapters such as lavapipe's "llvmpipe" only by name), `layout` (the `Model` as flat
//!   plain-data arrays in f32), `solver` (`GpuSolver`: the step), `ppd.wgsl` (the kernels, each
//!   the twin of a CPU kernel in `solver::kernels` and `math::svd`).
//! - What the GPU runs today: the paper's iteration `ppd` (one Jacobi sweep, with or without the
//!   step length) and `ppd-chebyshev` (its energy check on per-vertex differences from the
//!   checkpoint, within f32's rounding) on membranes with pins and scripted handles, loads and gravity. Obstacles,
//!   self-contact, attachments, strain limits and the other methods are CPU-only for now:
//!   [`supported`] names what a scene asks for that the GPU does not have.

mod backend;
#[cfg(feature = "gpu")]
mod context;
#[cfg(feature = "gpu")]
mod layout;
#[cfg(feature = "gpu")]
mod solver;
mod stepper;

pub use backend::{supported, Backend, GPU_METHODS};
#[cfg(feature = "gpu")]
pub use context::{AdapterChoice, GpuContext};
#[cfg(feature = "gpu")]
pub use layout::Terms;
#[cfg(feature = "gpu")]
pub use solver::{GpuSolver, Probe};
pub use stepper::Stepper;
