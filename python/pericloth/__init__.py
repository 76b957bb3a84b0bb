"""pericloth from Python: projective peridynamic simulation of hyperelastic membranes with
contact (Lu, Guo, He, Liu, TVCG 2023).

    import pericloth
    scene = pericloth.Scene.builtin("cloth-over-ball", quality="ci",
                                    overrides={"membrane.bending": 0.2})
    sim = pericloth.Simulation(scene, threads=2)
    sim.advance(10)                  # 10 output frames
    x = sim.positions                # (n, 3) float64, a copy
    sim.run("out/cob", frames=30)    # what `pericloth run` writes (a new Simulation)
    pericloth.check("out/cob")       # per frame: intersections, min distance

Parameter sweeps: :func:`pericloth.sweep` (Ray, or local processes), and
``python -m pericloth sweep GRID.toml``. The command ``pericloth`` stays the Rust program.
"""

from ._pericloth import (
    GIT_COMMIT,
    DivergedError,
    MeshError,
    OutputError,
    PericlothError,
    Scene,
    SceneError,
    Simulation,
    __version__,
    builtin_scenes,
    check,
    read_checkpoint,
)
from .sweep import sweep

__all__ = [
    "GIT_COMMIT",
    "DivergedError",
    "MeshError",
    "OutputError",
    "PericlothError",
    "Scene",
    "SceneError",
    "Simulation",
    "__version__",
    "builtin_scenes",
    "check",
    "read_checkpoint",
    "sweep",
]
