"""Shared fixtures: the Rust CLI the Python results are compared with."""

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli() -> Path:
    """The `pericloth` binary: $PERICLOTH_BIN, else the repository's release build (built
    here when missing)."""
    given = os.environ.get("PERICLOTH_BIN")
    if given:
        path = Path(given)
        assert path.is_file(), f"PERICLOTH_BIN={given} does not exist"
        return path
    path = REPO / "target" / "release" / "pericloth"
    if not path.is_file():
        subprocess.run(
            ["cargo", "build", "--release", "--locked", "--bin", "pericloth"], cwd=REPO, check=True
        )
    return path


def run_cli(cli: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(cli), *args], capture_output=True, text=True, check=True)
