"""The package's metadata admits Python 3.11-3.13, and its pinned dependencies resolve to wheels on
each of them (pip's dry run for another interpreter version, nothing installed)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.specifiers import SpecifierSet
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYTHONS = ("3.11", "3.12", "3.13")


def project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_requires_python_admits_every_supported_version():
    spec = SpecifierSet(project()["requires-python"])
    for version in PYTHONS:
        assert f"{version}.0" in spec, f"requires-python {spec} refuses {version}"
    assert "3.10.0" not in spec


def test_torch_pin_admits_the_cpu_build_on_this_disk():
    torch_req = next(r for r in project()["dependencies"] if r.startswith("torch"))
    spec = SpecifierSet(torch_req[len("torch") :])
    assert "2.13.0" in spec and "2.14.0" not in spec, torch_req


@pytest.mark.parametrize("version", ("3.12", "3.13"))
def test_pinned_dependencies_resolve_to_wheels_for(version, tmp_path):
    report = tmp_path / "report.json"
    cmd = [
        sys.executable, "-m", "pip", "install", "--dry-run", "--quiet", "--ignore-installed",
        "--only-binary=:all:", "--python-version", version, "--target", str(tmp_path / "target"),
        "--report", str(report), *project()["dependencies"],
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if done.returncode != 0 and ("NewConnectionError" in done.stderr or "Network is unreachable" in done.stderr):
        pytest.skip("no package index reachable from this machine")
    assert done.returncode == 0, done.stderr[-2000:]
    resolved = {item["metadata"]["name"].lower(): item["metadata"]["version"] for item in json.loads(report.read_text())["install"]}
    for name in ("torch", "warp-lang", "newton", "mujoco", "mujoco-warp", "usd-core"):
        assert name in resolved, f"{name} did not resolve for Python {version}"
    assert Version(resolved["torch"]) < Version("2.14"), "a torch beyond the CPU build's pin resolved"
