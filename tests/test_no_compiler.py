"""Every command runs with a PATH lacking a C compiler and gives the C backend's numbers.

Each command of ``eha-design`` runs twice in a subprocess, in its own folder with the same
relative output paths: once with this environment (C backend, skipped without a compiler) and
once with a PATH holding no compiler and ``$CC`` unset. Required of the second run:

- the same exit status (0 for every case here);
- the same stderr plus exactly one line ``warning: no C compiler found`` for a command that
  simulates (``simulate``, ``check``, ``optimise``, ``reproduce``, ``sweep``), and no extra line
  for one that does not (``info``, ``derive``, ``tune-pid``, ``export``);
- the same numbers: every number of the ``--json`` output and of every file written (CSV,
  JSON, exported code), within :data:`REL` / :data:`ABS`; wall times, the backend's name and
  file paths are left out (:data:`VOLATILE`).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
HAS_CC = any(shutil.which(c) for c in (os.environ.get("CC") or "gcc", "gcc", "cc", "clang"))

# Both backends evaluate the same CasADi expression graph in IEEE float64: compiled C at -O2
# without -ffast-math (no reassociation, no FMA contraction on x86-64 by default) and CasADi's
# VM. Only the order of a few operations may differ, ~1e-16 relative per operation; a stable
# loop of a few hundred samples keeps that under 1e-12, so 1e-9 is a margin of 1000 that a real
# difference (a different law, gain, substep or sample) exceeds by orders of magnitude. (Measured
# when written: every number bit-identical except the wall times.) ABS: values that are zero
# on one side and ~1e-17 on the other (an overshoot of exactly 0).
REL = 1e-9
ABS = 1e-12
#: Keys whose values are not results: wall times, which backend ran, where files went.
VOLATILE = {"wall_s", "wall_time_s", "timing", "backend", "compiled", "files", "path",
            "time_s", "elapsed_s"}
WARNING = "warning: no C compiler found"

pytestmark = pytest.mark.skipif(not HAS_CC, reason="needs a C compiler for the reference run")


def no_compiler_env(tmp_path: Path) -> dict:
    """This environment with a PATH that holds no C compiler (an empty folder) and no $CC."""
    empty = tmp_path / "bin_without_cc"
    empty.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env["PATH"] = str(empty)
    return env


def run_both(tmp_path: Path, *args: str, timeout: float = 600):
    """The command with and without a compiler, each in its own folder, at the same time (two
    processes: half the wall time on CI's two cores): ``[(C result, folder), (VM result,
    folder)]``, results as ``subprocess.CompletedProcess``."""
    argv = [sys.executable, "-m", "eha_design", *args]
    procs = []
    for name, env in (("c", os.environ.copy()), ("vm", no_compiler_env(tmp_path))):
        folder = tmp_path / name
        folder.mkdir()
        procs.append((subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True, cwd=folder, env=env), folder))
    out = []
    for p, folder in procs:
        try:
            stdout, stderr = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            for q, _ in procs:
                q.kill()
            raise
        out.append((subprocess.CompletedProcess(argv, p.returncode, stdout, stderr), folder))
    return out


def assert_same_run(c, vm, simulates: bool) -> None:
    """Exit statuses equal (0) and the VM run's stderr = the C run's + the one warning."""
    assert c.returncode == 0, c.stderr
    assert vm.returncode == c.returncode, vm.stderr
    c_lines = [ln for ln in c.stderr.splitlines() if ln.strip()]
    vm_lines = [ln for ln in vm.stderr.splitlines() if ln.strip()]
    extra = [ln for ln in vm_lines if WARNING in ln]
    assert len(extra) == (1 if simulates else 0), vm.stderr
    assert [ln for ln in vm_lines if WARNING not in ln] == c_lines, (c.stderr, vm.stderr)
    assert "Traceback" not in vm.stderr


def assert_same_numbers(a, b, where: str = "") -> None:
    """``a`` and ``b`` (parsed JSON) equal, numbers within REL/ABS, VOLATILE keys skipped."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (where, set(a) ^ set(b))
        for k in a:
            if k not in VOLATILE:
                assert_same_numbers(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_numbers(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(a, bool):
        assert isinstance(b, int | float), (where, a, b)
        if math.isnan(a):
            assert math.isnan(b), (where, a, b)
        else:
            assert b == pytest.approx(a, rel=REL, abs=ABS), where
    else:
        assert a == b, (where, a, b)


def same_json_stdout(c, vm) -> None:
    assert_same_numbers(json.loads(c.stdout), json.loads(vm.stdout), "stdout")


def same_csv(fa: Path, fb: Path) -> None:
    """Two CSV tables: same header, same cells (numbers within REL/ABS)."""
    with open(fa, newline="") as f:
        ra = list(csv.reader(f))
    with open(fb, newline="") as f:
        rb = list(csv.reader(f))
    assert ra[0] == rb[0] and len(ra) == len(rb), fa.name

    def num(s):
        try:
            return float(s)
        except ValueError:
            return s

    assert_same_numbers([[num(s) for s in r] for r in ra[1:]],
                        [[num(s) for s in r] for r in rb[1:]], fa.name)


@pytest.fixture(scope="module")
def design_file(tmp_path_factory):
    """The default design of wang2021 written once (both runs read the same design)."""
    from eha_design.model.params import load_model
    from eha_design.tuning.resolve import design_for

    path = tmp_path_factory.mktemp("d") / "design.toml"
    design_for(load_model("wang2021")).write(path)
    return path


@pytest.mark.parametrize("command", [["info", "wang2021", "--json"],
                                     ["derive", "wang2021", "--json"],
                                     ["tune-pid", "wang2021", "--json"]])
def test_commands_without_simulation(tmp_path, command):
    (c, _), (vm, _) = run_both(tmp_path, *command)
    assert_same_run(c, vm, simulates=False)
    same_json_stdout(c, vm)


@pytest.mark.parametrize("lang", ["c", "python"])
def test_export(tmp_path, design_file, lang):
    (c, fc), (vm, fv) = run_both(tmp_path, "export", "wang2021", "--lang", lang, "--out",
                                 "out", "--design", str(design_file))
    assert_same_run(c, vm, simulates=False)
    names = sorted(p.name for p in (fc / "out").iterdir())
    assert names == sorted(p.name for p in (fv / "out").iterdir()) and names
    for n in names:
        a, b = (fc / "out" / n), (fv / "out" / n)
        if n.endswith(".json"):
            assert_same_numbers(json.loads(a.read_text()), json.loads(b.read_text()), n)
        else:  # generated code: exactly the same text
            assert a.read_text() == b.read_text(), n


def test_simulate(tmp_path, design_file):
    (c, fc), (vm, fv) = run_both(tmp_path, "simulate", "wang2021", "--duration", "0.6",
                                 "--design", str(design_file), "--json", "--csv", "run.csv")
    assert_same_run(c, vm, simulates=True)
    a, b = json.loads(c.stdout), json.loads(vm.stdout)
    assert (a["backend"], b["backend"]) == ("c", "casadi")
    same_json_stdout(c, vm)
    same_csv(fc / "run.csv", fv / "run.csv")


def test_check(tmp_path, design_file):
    (c, _), (vm, _) = run_both(tmp_path, "check", "wang2021", "--design", str(design_file),
                               "--controller", "dvsmc", "--json")
    assert_same_run(c, vm, simulates=True)
    same_json_stdout(c, vm)


def test_optimise_short(tmp_path, design_file):
    """Two IPOPT iterations on one 0.3 s step: the VM's gradients are the compiled ones."""
    (c, _), (vm, _) = run_both(tmp_path, "optimise", "wang2021", "--design", str(design_file),
                               "--scenarios", "0.005", "--horizon", "0.3", "--starts", "1",
                               "--max-iter", "2", "--quiet", "--json")
    assert_same_run(c, vm, simulates=True)
    assert json.loads(vm.stdout)["timing"]["compiled"] is False
    same_json_stdout(c, vm)


def test_sweep_small(tmp_path, design_file):
    """Three plant samples on one worker: the Dask path, rolled on the VM without a compiler."""
    (c, fc), (vm, fv) = run_both(tmp_path, "sweep", "wang2021", "--design", str(design_file),
                                 "--runs", "3", "--param", "load.mass=pct:20", "--scenario",
                                 "step:0.1", "--duration", "0.4", "--spec", "overshoot_pct<=1",
                                 "--workers", "1", "--no-progress", "--json", "--out", "out")
    assert_same_run(c, vm, simulates=True)
    same_json_stdout(c, vm)
    same_csv(fc / "out" / "runs.csv", fv / "out" / "runs.csv")


@pytest.mark.slow  # two quick studies at once: ~10-20 s on an idle 2-core machine
def test_reproduce_quick(tmp_path):
    (c, fc), (vm, fv) = run_both(tmp_path, "reproduce", "--quick", "--out", "out")
    assert_same_run(c, vm, simulates=True)
    assert_same_numbers(json.loads((fc / "out" / "results.json").read_text()),
                        json.loads((fv / "out" / "results.json").read_text()), "results.json")


def test_simulate_batch_on_the_vm_matches_c(model, design_file):
    """The library's batch (``simulate_batch(backend="casadi")``, the rollout the sweep uses
    without a compiler) against the compiled batch: two plants, one 0.3 s step."""
    from eha_design.controller.design import load_design
    from eha_design.sim.run import simulate_batch

    design = load_design(design_file)
    loads = [model.with_values({"load.force": f}) for f in (3e3, 7e3)]  # [N]
    a = simulate_batch(model, "dvsmc", 0.01, 0.3, design, models=loads, raw=True, backend="c")
    b = simulate_batch(model, "dvsmc", 0.01, 0.3, design, models=loads, raw=True,
                       backend="casadi")
    for x, y in zip(a, b, strict=True):
        assert x.shape == y.shape
        assert y == pytest.approx(x, rel=REL, abs=ABS)  # REL/ABS: module comment
