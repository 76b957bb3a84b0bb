//! Which backend runs a scene's steps, and whether the GPU can run a given scene.

use crate::model::Model;
use crate::solver::{SolverMethod, SolverParams};
use serde::{Deserialize, Serialize};

/// `--backend` / `solver.backend`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// CPU threads (rayon): every method and every scene.
    #[default]
    Cpu,
    /// The GPU (wgpu compute): a hardware adapter, or the one named by `--gpu-adapter`.
    Gpu,
    /// A hardware GPU adapter where there is one and the scene runs on it, else the CPU.
    Auto,
}

/// The methods the GPU backend has.
pub const GPU_METHODS: &[SolverMethod] = &[SolverMethod::Ppd, SolverMethod::PpdChebyshev];

impl Backend {
    /// Its name in scene files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
            Backend::Auto => "auto",
        }
    }
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            "auto" => Ok(Backend::Auto),
            _ => Err(format!("unknown backend {s:?}: cpu, gpu or auto")),
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `Ok` where the GPU backend runs `model` under `params` as the CPU would; else what it lacks,
/// each item named as the scene names it.
pub fn supported(model: &Model, params: &SolverParams) -> Result<(), String> {
    let mut missing = Vec::new();
    if !GPU_METHODS.contains(&params.method) {
        let names: Vec<String> = GPU_METHODS.iter().map(|m| format!("\"{m}\"")).collect();
        missing.push(format!(
            "solver.method = \"{}\" (the GPU has {})",
            params.method,
            names.join(", ")
        ));
    }
    if params.jacobi_sweeps != 1 {
        missing.push(format!(
            "solver.jacobi_sweeps = {} (the GPU runs one sweep)",
            params.jacobi_sweeps
        ));
    }
    if !model.obstacles.is_empty() {
        missing.push(format!("{} obstacle(s)", model.obstacles.len()));
    }
    if params.contact.enabled {
        missing.push("self-contact (solver.contact.enabled = true)".into());
    }
    if model.air.is_active() {
        missing.push("air drag (air.drag)".into());
    }
    if model.membranes.iter().any(|m| m.strain_limit.is_set()) {
        missing.push("a strain limit (membrane.strain_limit)".into());
    }
    if missing.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "the GPU backend does not run this scene yet: it has {}; run it with --backend cpu",
            missing.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backends_parse_and_print() {
        for b in [Backend::Cpu, Backend::Gpu, Backend::Auto] {
            assert_eq!(b.name().parse::<Backend>().unwrap(), b);
        }
        assert!("cuda"
            .parse::<Backend>()
            .unwrap_err()
            .contains("cpu, gpu or auto"));
    }

    #[test]
    fn the_gpu_names_what_a_scene_needs_that_it_lacks() {
        let loaded = crate::scene::load("cloth-over-ball", &["quality=ci".to_string()]).unwrap();
        let built = loaded.build().unwrap();
        let err = supported(&built.model, &loaded.scene.solver_params()).unwrap_err();
        assert!(err.contains("solver.method = \"newton-pcg\""), "{err}");
        assert!(err.contains("\"ppd\""), "{err}");
        assert!(err.contains("obstacle"), "{err}");
        assert!(err.contains("self-contact"), "{err}");
        let sets = [
            "quality=ci".to_string(),
            "solver.method=ppd".to_string(),
            "solver.contact.enabled=false".to_string(),
        ];
        let loaded = crate::scene::load("hanging-cloth", &sets).unwrap();
        let built = loaded.build().unwrap();
        supported(&built.model, &loaded.scene.solver_params()).unwrap();
    }
}
