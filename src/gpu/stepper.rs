//! `Stepper`: a scene's steps on the backend it asks for (`solver.backend`), behind one
//! interface for `run` and `bench`.

use super::Backend;
use crate::model::{Model, State};
use crate::solver::{Solver, SolverParams, StepReport};

/// The steps of a run on the CPU solver or on the GPU.
pub struct Stepper {
    /// The CPU solver: it steps on the CPU backend; on the GPU it answers what the outputs
    /// ask of a solver (barrier energy, the checkpoint's solver state: `ppd` carries none).
    pub solver: Solver,
    #[cfg(feature = "gpu")]
    gpu: Option<super::GpuSolver>,
    /// What the backend choice decided, where it was not plain (`auto`).
    pub note: Option<String>,
}

impl Stepper {
    /// The backend of `params.backend` for `model` from `state` (`adapter`: `--gpu-adapter`).
    /// `gpu` is an error where it cannot run: no `gpu` feature, no adapter, or a scene the GPU
    /// does not run yet ([`super::supported`]); `auto` falls back to the CPU and says why.
    pub fn new(
        model: &Model,
        params: SolverParams,
        state: &State,
        adapter: Option<&str>,
    ) -> Result<Stepper, String> {
        let solver = Solver::new(model, params, state);
        let mut stepper = Stepper {
            solver,
            #[cfg(feature = "gpu")]
            gpu: None,
            note: None,
        };
        match params.backend {
            Backend::Cpu => {}
            Backend::Gpu => stepper.open_gpu(model, &params, state, adapter)?,
            Backend::Auto => {
                if let Err(why) = stepper.open_gpu(model, &params, state, adapter) {
                    stepper.note = Some(format!("backend auto: the CPU ({why})"));
                }
            }
        }
        Ok(stepper)
    }

    #[cfg(feature = "gpu")]
    fn open_gpu(
        &mut self,
        model: &Model,
        params: &SolverParams,
        state: &State,
        adapter: Option<&str>,
    ) -> Result<(), String> {
        super::supported(model, params)?;
        let ctx = super::GpuContext::new(&super::AdapterChoice::from_name(adapter))?;
        let gpu = super::GpuSolver::new(ctx, model, params, state)?;
        if params.backend == Backend::Auto {
            self.note = Some(format!("backend auto: the GPU, {}", gpu.adapter()));
        }
        self.gpu = Some(gpu);
        Ok(())
    }

    #[cfg(not(feature = "gpu"))]
    fn open_gpu(
        &mut self,
        model: &Model,
        params: &SolverParams,
        _state: &State,
        _adapter: Option<&str>,
    ) -> Result<(), String> {
        super::supported(model, params)?;
        Err(
            "this pericloth was built without the GPU backend: build it with \
             `cargo build --release --features gpu`"
                .into(),
        )
    }

    /// `cpu`, or `gpu` with the adapter.
    pub fn backend(&self) -> String {
        #[cfg(feature = "gpu")]
        if let Some(gpu) = &self.gpu {
            return format!("gpu: {}", gpu.adapter());
        }
        "cpu".into()
    }

    /// Positions and velocities set from outside (a resumed run's).
    pub fn set_state(&mut self, state: &State) {
        #[cfg(feature = "gpu")]
        if let Some(gpu) = &mut self.gpu {
            gpu.set_state(state);
        }
        let _ = state;
    }

    /// `steps` steps from `state`, each one's report (the GPU reads back once, at the end).
    pub fn advance(
        &mut self,
        model: &Model,
        state: &mut State,
        steps: usize,
    ) -> Result<Vec<StepReport>, String> {
        #[cfg(feature = "gpu")]
        if let Some(gpu) = &mut self.gpu {
            return gpu.advance(model, state, steps);
        }
        (0..steps)
            .map(|_| self.solver.step(model, state).map_err(|e| e.to_string()))
            .collect()
    }
}
