"""Parameter sweeps: every combination of a grid of scene overrides simulated as its own run,
on a Ray cluster (``engine="ray"``) or in local processes (``engine="processes"``), each with
its own run directory and a row of a summary table (``summary.csv``; also ``summary.parquet``
where pyarrow is installed).

Runs go to a temporary directory on whichever machine runs them and their files come back to
the driver through the engine (Ray's object store), so workers need no shared storage. A
failed run is a row with ``status = "failed"`` and its error; a rerun of the same sweep skips
every combination that has a row (pass ``retry_failed=True`` to run the failed ones again).
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import re
import shutil
import sys
import tempfile
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence, Union

SUMMARY_CSV = "summary.csv"
SUMMARY_PARQUET = "summary.parquet"

# the provenance of the run, as every stats.jsonl line records it (taken from the last)
PROVENANCE_COLUMNS = (
    "pericloth_version",
    "git_commit",
    "solver_method",
    "solver_integrator",
    "threads",
    "backend",
)

# the columns after the grid's keys, in order
RESULT_COLUMNS = [
    "frames",
    "simulated_seconds",
    "wall_seconds",
    "kinetic_energy",
    "elastic_energy",
    "total_energy",
    "energy_rise",
    "max_stretch",
    "min_height",
    "intersections",
    "min_distance",
    "steps",
    "steps_at_cap",
    "steps_unsolved",
    "steps_split",
    *PROVENANCE_COLUMNS,
]


def combinations(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, the first key varying slowest."""
    if not grid:
        raise ValueError("the grid is empty: give at least one key with a list of values")
    keys = list(grid)
    for k in keys:
        values = grid[k]
        if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
            raise ValueError(f"grid key {k!r}: expected a list of values, got {values!r}")
        if len(list(values)) == 0:
            raise ValueError(f"grid key {k!r}: the list of values is empty")
    return [dict(zip(keys, values)) for values in itertools.product(*(list(grid[k]) for k in keys))]


def run_name(params: Mapping[str, Any]) -> str:
    """A directory name for a combination: readable (the keys' last segments and the values)
    and unique (a hash of the exact keys and values)."""
    exact = json.dumps(sorted(params.items()), default=repr)
    digest = hashlib.sha1(exact.encode()).hexdigest()[:8]
    parts = []
    for k, v in params.items():
        text = json.dumps(v) if not isinstance(v, str) else v
        parts.append(f"{k.split('.')[-1]}={text}")
    readable = re.sub(r"[^A-Za-z0-9._=+-]+", "_", ",".join(parts))[:80]
    return f"{readable}-{digest}"


def _resolve_scene(scene: Any, quality: Optional[str]):
    from . import Scene, builtin_scenes

    if isinstance(scene, Scene):
        if quality is not None:
            raise ValueError("quality applies to a scene given by name or path, not to a Scene")
        return scene
    text = os.fspath(scene)
    if text in builtin_scenes():
        return Scene.builtin(text, quality=quality)
    return Scene.from_file(text, quality=quality)


def _collect(directory: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(directory)): p.read_bytes()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


def _summarise(stats_lines: list[dict[str, Any]], wall_seconds: float) -> dict[str, Any]:
    last = stats_lines[-1]
    later = stats_lines[1:] or stats_lines
    row = {
        "frames": last["frame"],
        "simulated_seconds": last["time"],
        "wall_seconds": wall_seconds,
        "kinetic_energy": last["kinetic_energy"],
        "elastic_energy": last["elastic_energy"],
        "total_energy": last.get("total_energy"),
        # the largest rise of the total energy over one frame (none: 0)
        "energy_rise": max(
            (
                b["total_energy"] - a["total_energy"]
                for a, b in zip(stats_lines, stats_lines[1:])
                if "total_energy" in a and "total_energy" in b
            ),
            default=0.0,
        ),
        "max_stretch": max(s["max_stretch"] for s in stats_lines),
        "min_height": min(s["min_height"] for s in stats_lines),
        "intersections": sum(s.get("intersections", 0) for s in stats_lines)
        if "intersections" in last
        else None,
        "min_distance": min(
            (s["min_distance"] for s in stats_lines if s.get("min_distance") is not None),
            default=None,
        ),
        "steps": sum(s["steps"] for s in later),
        "steps_at_cap": sum(s.get("steps_at_cap", 0) for s in later),
        "steps_unsolved": sum(s.get("steps_unsolved", 0) for s in later),
        "steps_split": sum(s.get("steps_split", 0) for s in later),
    }
    for key in PROVENANCE_COLUMNS:
        row[key] = last.get(key)
    return row


def run_one(
    scene: Any,
    params: Mapping[str, Any],
    frames: Optional[int],
    threads: int,
    certify: bool,
) -> dict[str, Any]:
    """One combination, run in a temporary directory: its summary row (without the status)
    and its files ``{relative path: bytes}``. Raises what the run raises."""
    from . import Simulation

    work = Path(tempfile.mkdtemp(prefix="pericloth-sweep-"))
    try:
        started = time.perf_counter()
        sim = Simulation(scene.with_overrides(dict(params)), threads=threads)
        sim.run(work / "run", frames=frames, certify=certify, progress=False)
        wall = time.perf_counter() - started
        lines = [
            json.loads(line)
            for line in (work / "run" / "stats.jsonl").read_text().splitlines()
            if line.strip()
        ]
        return {"row": _summarise(lines, wall), "files": _collect(work / "run")}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _write_run(out_dir: Path, name: str, files: Mapping[str, bytes]) -> None:
    """Writes a run's files as ``out_dir/name``, whole or not at all (a partial directory is
    renamed into place last)."""
    final = out_dir / name
    partial = out_dir / f".{name}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    for rel, data in files.items():
        path = partial / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    if final.exists():
        shutil.rmtree(final)
    partial.rename(final)


def _format(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def _parse(text: str) -> Any:
    """A summary cell back as the value it was written from (numbers, lists; empty: None)."""
    if text == "":
        return None
    if text in ("inf", "-inf", "nan"):
        return float(text)
    try:
        return json.loads(text)
    except ValueError:
        return text


def read_summary(out_dir: Union[str, os.PathLike]) -> list[dict[str, Any]]:
    """The rows of a sweep's ``summary.csv`` (numbers as numbers; empty when there is none)."""
    path = Path(out_dir) / SUMMARY_CSV
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _write_summary(out_dir: Path, keys: list[str], rows: list[dict[str, Any]]) -> None:
    columns = ["run", "status", "error", *keys, *RESULT_COLUMNS]
    extra = sorted({c for r in rows for c in r} - set(columns))
    columns += extra
    tmp = out_dir / f".{SUMMARY_CSV}.tmp"
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for r in rows:
            writer.writerow({c: _format(r.get(c)) for c in columns})
    tmp.replace(out_dir / SUMMARY_CSV)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    table = pa.table({c: [_format(r.get(c)) for r in rows] for c in columns})
    pq.write_table(table, out_dir / f".{SUMMARY_PARQUET}.tmp")
    (out_dir / f".{SUMMARY_PARQUET}.tmp").replace(out_dir / SUMMARY_PARQUET)


def _error_text(error: BaseException) -> str:
    cause = getattr(error, "cause", None)  # ray.exceptions.RayTaskError
    if isinstance(cause, BaseException):
        error = cause
    return f"{type(error).__name__}: {error}".splitlines()[0][:2000]


def _ray_engine(address: Optional[str], threads: int, ray_init: Mapping[str, Any]):
    try:
        import ray
    except ImportError as e:
        raise ImportError(
            'engine="ray" needs Ray: pip install "pericloth[ray]" (or use engine="processes")'
        ) from e
    if not ray.is_initialized():
        kwargs = dict(ray_init)
        kwargs.setdefault("include_dashboard", False)
        kwargs.setdefault("log_to_driver", False)
        ray.init(address=address, **kwargs)
    remote = ray.remote(num_cpus=threads, max_retries=0)(run_one)

    def submit(args):
        return remote.remote(*args)

    def collect(pending: list) -> list:
        done, _ = ray.wait(pending, num_returns=1)
        out = []
        for ref in done:
            try:
                out.append((ref, ray.get(ref), None))
            except Exception as e:  # the task's error, recorded as a failed run
                out.append((ref, None, e))
        return out

    return submit, collect, None


def _process_engine(max_workers: int):
    import multiprocessing

    pool = ProcessPoolExecutor(
        max_workers=max_workers, mp_context=multiprocessing.get_context("spawn")
    )

    def submit(args):
        return pool.submit(run_one, *args)

    def collect(pending: list) -> list:
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        out = []
        for fut in done:
            error = fut.exception()
            out.append((fut, None if error else fut.result(), error))
        return out

    return submit, collect, pool


def sweep(
    scene: Any,
    grid: Mapping[str, Sequence[Any]],
    out_dir: Union[str, os.PathLike],
    *,
    frames: Optional[int] = None,
    quality: Optional[str] = None,
    engine: str = "auto",
    address: Optional[str] = None,
    threads_per_task: int = 1,
    max_workers: Optional[int] = None,
    certify: bool = True,
    retry_failed: bool = False,
    ray_init: Optional[Mapping[str, Any]] = None,
    progress: Union[bool, Callable[[dict[str, Any]], Any]] = True,
) -> list[dict[str, Any]]:
    """Runs every combination of ``grid`` (``{"dotted.key": [values, ...]}``, as ``--set``)
    on ``scene`` (a :class:`pericloth.Scene`, a built-in scene's name or a scene file, then at
    ``quality``) for ``frames`` frames (default: the scene's), each into
    ``out_dir/<run name>`` with a row in ``out_dir/summary.csv``; returns the summary's rows.

    ``engine``: ``"ray"`` (tasks on ``ray.init(address=address)``: a local instance by
    default, or a running cluster; ``ray_init`` adds arguments to ``ray.init``),
    ``"processes"`` (local processes, ``max_workers`` of them, default cores /
    threads_per_task), or ``"auto"`` (Ray when it is installed). Each task runs one simulation
    with ``threads_per_task`` threads. ``certify`` adds the exact intersection count and the
    closest distance of every frame to the summary.
    """
    if threads_per_task < 1:
        raise ValueError("threads_per_task must be at least 1")
    base = _resolve_scene(scene, quality)
    combos = combinations(grid)
    keys = list(grid)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = [run_name(p) for p in combos]
    if len(set(names)) != len(names):
        raise ValueError("the grid has repeated combinations")

    previous = {r["run"]: r for r in read_summary(out)}
    rows: dict[str, dict[str, Any]] = dict(previous)
    todo = []
    for name, params in zip(names, combos):
        old = previous.get(name)
        if old is not None and old.get("status") == "ok" and (out / name).is_dir():
            continue
        if old is not None and old.get("status") == "failed" and not retry_failed:
            continue
        todo.append((name, params))

    if engine == "auto":
        try:
            import ray  # noqa: F401

            engine = "ray"
        except ImportError:
            engine = "processes"
    if not todo:
        return [rows[n] for n in names]
    if engine == "ray":
        submit, collect, closer = _ray_engine(address, threads_per_task, ray_init or {})
    elif engine == "processes":
        workers = max_workers or max(1, (os.cpu_count() or 1) // threads_per_task)
        submit, collect, closer = _process_engine(workers)
    else:
        raise ValueError(f'engine must be "ray", "processes" or "auto", got {engine!r}')

    def report(row):
        if progress is True:
            status = row["status"] if row["status"] == "ok" else f"FAILED ({row['error']})"
            print(f"pericloth sweep: {row['run']}: {status}", file=sys.stderr)
        elif callable(progress):
            progress(row)

    try:
        pending = {submit((base, params, frames, threads_per_task, certify)): (name, params)
                   for name, params in todo}
        while pending:
            for handle, result, error in collect(list(pending)):
                name, params = pending.pop(handle)
                row: dict[str, Any] = {"run": name, **params}
                if error is None:
                    _write_run(out, name, result["files"])
                    row.update(status="ok", error=None, **result["row"])
                else:
                    row.update(status="failed", error=_error_text(error))
                rows[name] = row
                _write_summary(out, keys, [rows[n] for n in names if n in rows]
                               + [r for n, r in rows.items() if n not in names])
                report(row)
    finally:
        if closer is not None:
            closer.shutdown(cancel_futures=True)
    return [rows[n] for n in names]
