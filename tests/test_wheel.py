"""A normal (non-editable) install: the wheel carries the model files and ``py.typed``, and the
installed package runs ``eha-design info`` and a short ``simulate`` from outside the source tree.

0.1.0 failed here: ``eha-design info wang2021`` -> "model file 'wang2021' not found (shipped
models: )", the models lived beside the package, not in it.

The wheel is installed with ``--no-deps`` into a fresh virtual environment whose dependencies
(numpy, CasADi, ...) are the ones of this test run, added by a ``.pth`` file: what is tested is
the package as installed, not a download of its dependencies (that keeps the test under a
minute and offline once the build backend is at hand).
"""

import importlib
import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

import eha_design
from eha_design.model.params import load_model
from eha_design.sim.run import simulate

ROOT = Path(eha_design.__file__).resolve().parents[1]
DEPENDENCIES = ("numpy", "scipy", "sympy", "casadi", "control", "matplotlib")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (ROOT / "pyproject.toml").is_file(),
                       reason="needs the source tree (pyproject.toml) to build the wheel"),
]


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)


def _has_build_backend() -> bool:
    try:
        import setuptools
    except ImportError:
        return False
    return int(setuptools.__version__.split(".")[0]) >= 77


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    if _run([sys.executable, "-m", "pip", "--version"]).returncode != 0:
        pytest.skip("pip is not available to build the wheel")
    # The build backend of this environment if it is recent enough (offline); else pip's
    # isolated build, which downloads setuptools (needs network).
    isolated = not _has_build_backend()
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-cache-dir", "-q",
           "-w", str(out), str(ROOT)]
    if not isolated:
        cmd.insert(4, "--no-build-isolation")
    proc = _run(cmd)
    if proc.returncode != 0:
        if isolated:
            pytest.skip("building the wheel needs setuptools>=77 (pip install "
                        f"'setuptools>=77') or network for pip: {proc.stderr.strip()[-300:]}")
        pytest.fail(f"pip wheel failed: {proc.stderr}")
    (path,) = out.glob("eha_design-*.whl")
    return path


def test_wheel_carries_the_model_files_and_py_typed(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = sorted(p.name for p in (ROOT / "eha_design" / "model" / "files").glob("*.toml"))
    assert shipped and {f"eha_design/model/files/{n}" for n in shipped} <= names
    assert "eha_design/py.typed" in names


def test_installed_wheel_runs_info_and_simulate(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    proc = _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps",
                 "--no-index", "-q", str(wheel)])
    assert proc.returncode == 0, proc.stderr
    site = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
    deps = sorted({str(Path(importlib.import_module(m).__file__).resolve().parents[1])
                   for m in DEPENDENCIES})
    Path(site.stdout.strip(), "test_dependencies.pth").write_text("\n".join(deps) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["EHA_DESIGN_CACHE"] = str(tmp_path / "cache")
    env["MPLBACKEND"] = "Agg"

    where = _run([str(python), "-c", "import eha_design; print(eha_design.__file__)"],
                 cwd=tmp_path, env=env)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(env_dir)  # the installed copy

    info = _run([str(env_dir / "bin" / "eha-design"), "info", "wang2021"], cwd=tmp_path, env=env)
    assert info.returncode == 0, info.stderr
    assert "Model wang2021" in info.stdout
    assert str(env_dir) in info.stdout  # "File: <venv>/.../eha_design/model/files/wang2021.toml"

    sim = _run([str(env_dir / "bin" / "eha-design"), "simulate", "wang2021", "--controller",
                "pid", "--reference", "step:0.01", "--duration", "0.3", "--backend", "casadi",
                "--json"], cwd=tmp_path, env=env)
    assert sim.returncode == 0, sim.stderr
    out = json.loads(sim.stdout)
    # The installed copy computes what the source tree computes (same inputs, same backend;
    # 1e-12 m: round-off of the same CasADi evaluation order).
    here = simulate(load_model("wang2021"), "pid", 0.01, duration=0.3, backend="casadi")
    assert out["final"]["x"] == pytest.approx(float(here.x[-1]), rel=0, abs=1e-12)
