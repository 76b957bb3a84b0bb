"""The Python simulation against the CLI (bit for bit), arrays, errors."""

import json
from pathlib import Path

import numpy as np
import pytest

import pericloth
from conftest import run_cli

TIMING_KEYS = {"wall_ms", "global_ms", "broad_phase_ms", "ccd_ms", "local_ms"}


def ci(name: str, **overrides) -> pericloth.Scene:
    return pericloth.Scene.builtin(name, quality="ci", overrides=overrides or None)


@pytest.mark.parametrize("name", ["hanging-cloth", "cloth-over-ball"])
def test_steps_match_the_cli_bit_for_bit(cli, tmp_path, name):
    frames = 3
    run_cli(cli, "run", name, "--set", "quality=ci", "--frames", str(frames), "--threads", "2",
            "--out", str(tmp_path / "cli"), "--quiet")
    expected = pericloth.read_checkpoint(tmp_path / "cli")
    assert expected["frame"] == frames
    sim = pericloth.Simulation(ci(name), threads=2)
    sim.advance(frames)
    assert sim.time == expected["time"]
    assert np.array_equal(sim.positions, expected["positions"])
    assert np.array_equal(sim.velocities, expected["velocities"])
    # a step loop in Python is the same simulation
    loop = pericloth.Simulation(ci(name), threads=1)
    for _ in range(frames * loop.steps_per_frame):
        report = loop.step()
    assert report["solved"] and not report["at_cap"]
    assert np.array_equal(loop.positions, expected["positions"])


def read_stats(path: Path):
    lines = [json.loads(l) for l in path.read_text().splitlines() if l.strip()]
    return [{k: v for k, v in l.items() if k not in TIMING_KEYS} for l in lines]


def test_run_writes_what_the_cli_writes(cli, tmp_path):
    run_cli(cli, "run", "cloth-over-ball", "--set", "quality=ci", "--set", "layers=2",
            "--frames", "3", "--threads", "2", "--certify", "--out", str(tmp_path / "cli"),
            "--quiet")
    sim = pericloth.Simulation(ci("cloth-over-ball", layers=2), threads=2)
    seen = []
    summary = sim.run(tmp_path / "py", frames=3, certify=True,
                      progress=lambda stats, total: seen.append((stats["frame"], total)))
    assert summary["frames"] == 3 and not summary["interrupted"]
    assert seen == [(0, 3), (1, 3), (2, 3), (3, 3)]
    cli_files = sorted(p.name for p in (tmp_path / "cli").iterdir())
    py_files = sorted(p.name for p in (tmp_path / "py").iterdir())
    assert py_files == cli_files
    assert "frame_00003.ply" in py_files and "animation.pc2" in py_files
    for name in py_files:
        a, b = (tmp_path / "cli" / name), (tmp_path / "py" / name)
        if name == "stats.jsonl":
            assert read_stats(a) == read_stats(b)
            assert "intersections" in read_stats(b)[-1]
        else:
            assert a.read_bytes() == b.read_bytes(), name
    # the simulation now holds the run's last frame
    assert np.array_equal(sim.positions, pericloth.read_checkpoint(tmp_path / "py")["positions"])
    assert pericloth.check(tmp_path / "py")[-1]["intersections"] == 0
    # and a run is only from the start
    with pytest.raises(pericloth.SceneError, match="make a new Simulation"):
        sim.run(tmp_path / "again", frames=1)


def test_arrays_have_their_shapes_and_dtypes():
    sim = pericloth.Simulation(ci("cloth-over-ball", layers=2), threads=1)
    n = sim.vertex_count
    for a in (sim.positions, sim.velocities, sim.rest_positions):
        assert a.shape == (n, 3) and a.dtype == np.float64
    assert sim.triangles.dtype == np.int64 and sim.triangles.shape[1] == 3
    assert sim.triangles.max() == n - 1
    assert sim.masses.shape == (n,) and (sim.masses > 0).all()
    layers = sim.membranes
    assert [m["layer"] for m in layers] == [0, 1]
    assert layers[0]["vertices"].stop == layers[1]["vertices"].start
    assert layers[1]["vertices"].stop == n
    # copies: writing to one changes nothing
    p = sim.positions
    p[:] = 0.0
    assert not np.array_equal(sim.positions, p)
    assert sim.last_report is None
    report = sim.step()
    assert report == sim.last_report and report["iterations"] >= 1


def test_bad_arrays_are_refused_with_what_is_wrong():
    sim = pericloth.Simulation(ci("hanging-cloth"), threads=1)
    n = sim.vertex_count
    good = sim.positions
    with pytest.raises(ValueError, match=rf"positions must have shape \({n}, 3\), got \({n}, 2\)"):
        sim.set_positions(good[:, :2].copy())
    with pytest.raises(ValueError, match="shape"):
        sim.set_positions(good[:-1])
    bad = good.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"positions\[7, 2\] is NaN: every value must be finite"):
        sim.set_positions(bad)
    with pytest.raises(TypeError, match="dtype float64, got float32"):
        sim.set_positions(good.astype(np.float32))
    with pytest.raises(TypeError, match="NumPy array"):
        sim.set_positions(good.tolist())
    with pytest.raises(ValueError, match=r"velocities\[0, 0\] is inf"):
        v = np.zeros((n, 3))
        v[0, 0] = np.inf
        sim.set_velocities(v)
    with pytest.raises(pericloth.SceneError, match="handle 9 does not exist"):
        sim.set_handle_target(9, np.zeros((1, 3)))
    k = len(sim.handle_vertices(0))
    with pytest.raises(ValueError, match=rf"targets of handle 0 must have shape \({k}, 3\)"):
        sim.set_handle_target(0, np.zeros((k + 1, 3)))
    # nothing of that changed the simulation; a good array is taken (non-contiguous too)
    assert np.array_equal(sim.positions, good)
    doubled = np.repeat(good, 2, axis=0)[::2]
    sim.set_positions(doubled)
    assert np.array_equal(sim.positions, good)


def test_positions_that_intersect_are_refused():
    sim = pericloth.Simulation(ci("cloth-over-ball", layers=2), threads=1)
    p = sim.positions
    low, high = sim.membranes[0]["vertices"], sim.membranes[1]["vertices"]
    tilted = p[low] + np.outer(0.05 * p[low][:, 0], [0.0, 1.0, 0.0])
    p[high] = tilted
    with pytest.raises(pericloth.SceneError, match="the positions set intersect"):
        sim.set_positions(p)


def test_set_positions_moves_the_cloth_and_the_run_goes_on():
    sim = pericloth.Simulation(ci("cloth-over-ball"), threads=1)
    p = sim.positions + np.array([0.0, 0.05, 0.0])
    sim.set_positions(p)
    assert np.array_equal(sim.positions, p)
    sim.advance(2)
    assert sim.positions[:, 1].max() < p[:, 1].max()  # it falls from there
    assert sim.last_report["clamped_vertices"] >= 0


def test_handle_targets_drive_the_cloth():
    sim = pericloth.Simulation(ci("hanging-cloth"), threads=1)
    vertices = sim.handle_vertices(0)
    start = sim.positions[vertices]
    for k in range(1, 21):
        sim.set_handle_target(0, start + np.array([0.0, 0.0, 0.002 * k]))
        sim.step()
        assert np.array_equal(sim.positions[vertices], start + np.array([0.0, 0.0, 0.002 * k]))
    # the free cloth follows the handle
    free = np.setdiff1d(np.arange(sim.vertex_count), vertices)
    assert sim.positions[free, 2].mean() > sim.rest_positions[free, 2].mean() + 1e-3
    # and the pin holds them where they started once the target is cleared
    sim.clear_handle_target(0)
    sim.step()
    assert np.array_equal(sim.positions[vertices], start)
    with pytest.raises(pericloth.SceneError, match="handle 3 does not exist"):
        sim.clear_handle_target(3)


def test_scene_errors_carry_the_cli_message():
    with pytest.raises(pericloth.SceneError, match="unknown field `nosuchkey`"):
        ci("hanging-cloth", **{"membrane.nosuchkey": 1})
    with pytest.raises(pericloth.SceneError, match='invalid type: string "soft"'):
        ci("hanging-cloth", **{"membrane.material.s0": "soft"})
    with pytest.raises(pericloth.SceneError, match="not a built-in scene"):
        pericloth.Scene.builtin("no-such-scene")
    with pytest.raises(pericloth.SceneError, match="unknown quality `huge`"):
        pericloth.Scene.builtin("hanging-cloth", quality="huge")
    with pytest.raises(pericloth.SceneError, match="override `membrane.bending`"):
        ci("hanging-cloth", **{"membrane.bending": object()})
    with pytest.raises(pericloth.SceneError, match="s0 must be a positive number"):
        pericloth.Simulation(ci("hanging-cloth", **{"membrane.material.s0": -1.0}))
    with pytest.raises(pericloth.SceneError, match="no such scene file"):
        pericloth.Scene.from_file("/nonexistent/scene.toml")
    with pytest.raises(pericloth.PericlothError, match="no frame_"):
        pericloth.check(Path(__file__).parent)
    with pytest.raises(ValueError, match="threads must be at least 1"):
        pericloth.Simulation(ci("hanging-cloth"), threads=0)


def test_scenes_from_text_and_files_round_trip(tmp_path):
    scene = ci("hanging-cloth", **{"membrane.material.s0": 800.0})
    text = scene.to_toml()
    assert "s0 = 800.0" in text
    again = pericloth.Scene.from_toml(text)
    assert again.to_toml() == text
    (tmp_path / "s.toml").write_text(text)
    assert pericloth.Scene.from_file(tmp_path / "s.toml").to_toml() == text
    assert scene.with_overrides({"membrane.bending": 0.2}).to_toml() != text
    import pickle

    assert pickle.loads(pickle.dumps(scene)).to_toml() == text
    # a scene file's mesh path relative to it still resolves from another working directory
    # (a sweep's worker): the base directory is absolute
    import os

    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "square.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n")
    (tmp_path / "square.toml").write_text(
        'name = "square"\n[[membrane]]\n'
        'mesh = { generator = "file", path = "meshes/square.obj" }\n'
        'material = { model = "stretching", s0 = 500.0 }\n')
    here = os.getcwd()
    try:
        os.chdir(tmp_path)
        relative = pericloth.Scene.from_file("square.toml")
    finally:
        os.chdir(here)
    assert relative.base_dir.is_absolute() and relative.base_dir == tmp_path
    moved = pickle.loads(pickle.dumps(relative))
    assert moved.base_dir == tmp_path
    assert pericloth.Simulation(moved, threads=1).vertex_count == 4
