"""Shared fixtures: the Rust CLI the Python results are compared with."""

import os
import subprocess
from pathlib import Path

import pytest

import pericloth

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli() -> Path:
    """The `pericloth` binary: $PERICLOTH_BIN, else the repository's release build (brought up
    to date here). It must be the build of the package's commit: bit-for-bit comparisons with
    another build would fail on its provenance, or worse, on its numbers."""
    given = os.environ.get("PERICLOTH_BIN")
    if given:
        path = Path(given)
        assert path.is_file(), f"PERICLOTH_BIN={given} does not exist"
    else:
        path = REPO / "target" / "release" / "pericloth"
        subprocess.run(
            ["cargo", "build", "--release", "--locked", "--bin", "pericloth"], cwd=REPO, check=True
        )
    version = subprocess.run([str(path), "--version"], capture_output=True, text=True).stdout
    assert pericloth.GIT_COMMIT in version, (
        f"{path} is `{version.strip()}`, the Python package is commit {pericloth.GIT_COMMIT}: "
        "rebuild one of them (cargo build --release; pip install ./python)"
    )
    return path


def run_cli(cli: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(cli), *args], capture_output=True, text=True, check=True)
