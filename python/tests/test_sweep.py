"""Sweeps: in local processes, on a local Ray instance, on a Ray cluster by address; failed
combinations recorded; reruns skip what is done."""

import csv
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import pericloth
from pericloth.sweep import read_summary

# four good combinations and a bad one (s0 must be positive)
GRID = {"membrane.material.s0": [300.0, 500.0, 800.0, 1200.0, -1.0]}
FRAMES = 2


def ray_or_skip():
    try:
        import ray
    except ImportError:
        if os.environ.get("PERICLOTH_REQUIRE_RAY"):
            raise
        pytest.skip("ray is not installed (pip install 'pericloth[ray]')")
    return ray


def check_sweep(out: Path, rows):
    assert len(rows) == 5
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(ok) == 4 and len(failed) == 1
    assert failed[0]["membrane.material.s0"] == -1.0
    assert "SceneError" in failed[0]["error"] and "s0 must be a positive number" in failed[0]["error"]
    dirs = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert dirs == sorted(r["run"] for r in ok)
    for r in ok:
        run = out / r["run"]
        assert (run / "frame_00002.ply").is_file() and (run / "animation.pc2").is_file()
        assert r["frames"] == FRAMES and r["intersections"] == 0
        assert r["solver_method"] and r["pericloth_version"] == pericloth.__version__
        assert int(r["threads"]) == 1
        # the energy of the last frame's stats line; the hanging cloth never gains energy
        last = json.loads((run / "stats.jsonl").read_text().splitlines()[-1])
        assert abs(r["total_energy"] - last["total_energy"]) <= 1e-9 * abs(last["total_energy"])
        assert r["energy_rise"] <= 1e-9
        assert pericloth.check(run)[-1]["intersections"] == 0
    table = read_summary(out)
    assert len(table) == 5 and {t["run"] for t in table} == {r["run"] for r in rows}
    # a stiffer cloth stretches less
    stretch = {float(t["membrane.material.s0"]): float(t["max_stretch"]) for t in table if t["status"] == "ok"}
    assert stretch[1200.0] < stretch[300.0]


def check_rerun_does_nothing(out: Path, **kwargs):
    before = (out / "summary.csv").read_bytes()
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    ran = []
    rows = pericloth.sweep("hanging-cloth", GRID, out, quality="ci", frames=FRAMES,
                           progress=ran.append, **kwargs)
    assert ran == [] and len(rows) == 5
    assert (out / "summary.csv").read_bytes() == before
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == stamps


def test_sweep_in_local_processes(tmp_path):
    out = tmp_path / "sweep"
    rows = pericloth.sweep("hanging-cloth", GRID, out, quality="ci", frames=FRAMES,
                           engine="processes", max_workers=2, progress=False)
    check_sweep(out, rows)
    check_rerun_does_nothing(out, engine="processes")
    # a removed run directory is run again, the rest is not
    victim = next(r["run"] for r in rows if r["status"] == "ok")
    shutil.rmtree(out / victim)
    ran = []
    pericloth.sweep("hanging-cloth", GRID, out, quality="ci", frames=FRAMES,
                    engine="processes", progress=ran.append)
    assert [r["run"] for r in ran] == [victim] and (out / victim).is_dir()


def test_sweep_on_a_local_ray_instance(tmp_path):
    ray = ray_or_skip()
    out = tmp_path / "sweep"
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        rows = pericloth.sweep("hanging-cloth", GRID, out, quality="ci", frames=FRAMES,
                               engine="ray", progress=False)
        check_sweep(out, rows)
        check_rerun_does_nothing(out, engine="ray")
    finally:
        ray.shutdown()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_sweep_on_a_ray_cluster_by_address(tmp_path):
    ray = ray_or_skip()
    ray_cli = Path(sys.executable).parent / "ray"
    port = free_port()
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    subprocess.run([str(ray_cli), "start", "--head", "--node-ip-address=127.0.0.1",
                    f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
                    "--disable-usage-stats"], check=True, env=env, capture_output=True)
    out = tmp_path / "sweep"
    try:
        rows = pericloth.sweep("hanging-cloth", GRID, out, quality="ci", frames=FRAMES,
                               engine="ray", address=f"127.0.0.1:{port}", progress=False)
        assert ray.is_initialized()
        nodes = ray.nodes()
        assert len(nodes) == 1 and nodes[0]["Alive"]
        check_sweep(out, rows)
        check_rerun_does_nothing(out, engine="ray", address=f"127.0.0.1:{port}")
    finally:
        ray.shutdown()
        subprocess.run([str(ray_cli), "stop", "--force"], env=env, capture_output=True)


def test_python_m_pericloth_sweep_reads_a_toml_grid(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        'scene = "hanging-cloth"\nquality = "ci"\nframes = 1\nout_dir = "results"\n'
        '[set]\n"membrane.bending" = 0.05\n'
        '[grid]\n"membrane.material.s0" = [400.0, 900.0]\n'
    )
    done = subprocess.run([sys.executable, "-m", "pericloth", "sweep", str(grid),
                           "--engine", "processes"], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "2 of 2 runs ok" in done.stdout
    with (tmp_path / "results" / "summary.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [t["membrane.material.s0"] for t in table] == ["400.0", "900.0"]
    scene = (tmp_path / "results" / table[0]["run"] / "scene.toml").read_text()
    assert "bending = 0.05" in scene
    bad = tmp_path / "bad.toml"
    bad.write_text('scene = "hanging-cloth"\ngird = {}\n')
    done = subprocess.run([sys.executable, "-m", "pericloth", "sweep", str(bad)],
                          capture_output=True, text=True)
    assert done.returncode != 0 and "unknown key(s) gird" in done.stderr
