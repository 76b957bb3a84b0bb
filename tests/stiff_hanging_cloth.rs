//! Issue #10: a solved step is as stiff as the material. The s₀ = 5000 N/m hanging cloth of
//! Fig. 7 (`hanging-cloth` with the scene's own solver settings: its method, cap and force
//! tolerance) hangs as far as the static strip of the same law under its own weight — within
//! 5 % of the elongation, where the unconverged Jacobi steps of the paper's iteration at the same
//! cap gave +177 % (docs/reproduce-quick). The run starts unstretched and rings about the
//! static shape, so the mean over the second half of the run is compared.

use pericloth::math::{Real, Vec3};
use pericloth::reproduce::measure::hanging_length;
use pericloth::reproduce::sim::Sim;

/// Mean hanging length over the second half of `frames` frames, and the static strip's.
fn hanging(overrides: &[&str], frames: usize) -> (Real, Real, Real, usize) {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let mut sim = Sim::load("hanging-cloth", &overrides).expect("scene");
    let top = sim
        .model
        .rest_positions
        .iter()
        .map(|p| p.y)
        .fold(Real::NEG_INFINITY, Real::max);
    let lowest = |sim: &Sim| {
        sim.state
            .positions
            .iter()
            .map(|p| p.y)
            .fold(Real::INFINITY, Real::min)
    };
    let mut samples = Vec::new();
    let mut at_cap = 0;
    for _ in 0..frames {
        sim.advance_frame(&mut |sim, report| {
            samples.push(top - lowest(sim));
            at_cap += report.at_cap as usize;
        })
        .expect("frame");
    }
    let half = &samples[samples.len() / 2..];
    let mean = half.iter().sum::<Real>() / half.len() as Real;
    let membrane = sim.model.membranes[0];
    let rest = top
        - sim
            .model
            .rest_positions
            .iter()
            .map(|p| p.y)
            .fold(Real::INFINITY, Real::min);
    let law = membrane.material;
    let g = sim.model.gravity.length();
    let expected = hanging_length(rest, membrane.density, g, membrane.clamp.max, |l| {
        law.principal_stress(Vec3::new(l, 1.0, 1.0)).x
    });
    (mean, expected, rest, at_cap)
}

#[test]
fn the_stiffest_fig7_cloth_hangs_as_far_as_the_static_strip() {
    // the ci size and step, the scene's solver settings, 1 s of simulated time
    let (mean, expected, rest, at_cap) = hanging(
        &[
            "quality=ci",
            "membrane.material.s0=5000",
            "output.frames=30",
        ],
        30,
    );
    let (elongation, static_elongation) = (mean - rest, expected - rest);
    assert!(static_elongation > 0.0);
    let error = (elongation - static_elongation) / static_elongation;
    assert_eq!(at_cap, 0, "steps at the cap");
    assert!(
        error.abs() <= 0.05,
        "elongation {:.3} mm vs the static strip's {:.3} mm ({:+.1} %)",
        elongation * 1e3,
        static_elongation * 1e3,
        error * 100.0
    );
}
