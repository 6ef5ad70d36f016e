"""Command-line usability: backends without a compiler, output paths checked first, signals,
closed pipes, bounds on --substeps/--duration, the open-loop reference, limit flags."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from eha_design.cli import main

REPO = Path(__file__).resolve().parent.parent


def run_cli(argv, capsys):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(code, err, *needles):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[-1], (n, lines[-1])


def no_compiler_env(tmp_path) -> dict:
    """The environment with a PATH that holds no C compiler (and no $CC)."""
    empty = tmp_path / "bin_without_cc"
    empty.mkdir(exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env["PATH"] = str(empty)
    return env


# --------------------------------------------------------------------------- backends


@pytest.fixture(scope="module")
def design_file(tmp_path_factory):
    """The default design written once (the default design takes seconds to compute)."""
    from eha_design.model.params import load_model
    from eha_design.tuning.resolve import design_for

    path = tmp_path_factory.mktemp("d") / "design.toml"
    design_for(load_model("wang2021")).write(path)
    return path


def _simulate_json(env, design_file, *extra):
    r = subprocess.run([sys.executable, "-m", "eha_design", "simulate", "wang2021", "--json",
                        "--duration", "0.6", "--design", str(design_file), *extra],
                       capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
    return r


def test_explicit_c_backend_without_compiler_is_one_line(tmp_path, design_file):
    r = _simulate_json(no_compiler_env(tmp_path), design_file, "--backend", "c")
    one_line_error(r.returncode, r.stderr, "--backend c", "C compiler")
    r = subprocess.run([sys.executable, "-m", "eha_design", "reproduce", "--backend", "c",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       cwd=REPO, env=no_compiler_env(tmp_path), timeout=120)
    one_line_error(r.returncode, r.stderr, "--backend c")


@pytest.mark.parametrize("command", ["simulate", "reproduce", "optimise", "check", "sweep"])
def test_commands_that_simulate_take_backend(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert "--backend {c,casadi" in capsys.readouterr().out


# --------------------------------------------------------------------------- output paths


def test_output_files_checked_before_computing(tmp_path, capsys, monkeypatch):
    model_file = REPO / "models" / "wang2021.toml"
    ro_parent = Path("/proc/eha_design_no_such_dir")  # cannot be created by anyone, root too
    cases = [
        (["simulate", "--csv", tmp_path], "is a directory"),
        (["simulate", "--csv", tmp_path / "missing" / "x.csv"], "does not exist"),
        (["simulate", "--plot", Path("/proc") / "x.png"], "cannot write"),
        (["simulate", "--csv", ro_parent / "x.csv"], "does not exist"),
        (["simulate", model_file, "--csv", model_file], "input of this command"),
        (["tune-pid", "--write", tmp_path], "is a directory"),
        (["tune-pid", model_file, "--write", model_file], "input of this command"),
        (["optimise", "--write", tmp_path / "no" / "d.toml"], "does not exist"),
        (["reproduce", "--out", model_file], "not a folder"),
        (["export", "--lang", "c", "--out", model_file], "not a folder"),
        (["sweep", "--out", model_file], "not a folder"),
        (["sweep", "--out", REPO / "models"], "did not write"),
    ]
    import eha_design.model.params as params

    def computed(*_a, **_k):
        raise AssertionError("the model was loaded before the output path was checked")

    # refused before any model is loaded (let alone a design computed, which takes seconds)
    monkeypatch.setattr(params, "load_model", computed)
    for argv, needle in cases:
        code, out, err = run_cli(argv, capsys)
        one_line_error(code, err, needle)


def test_existing_output_file_is_overwritten(tmp_path, capsys, design_file):
    csv = tmp_path / "run.csv"
    csv.write_text("old")
    code, out, err = run_cli(["simulate", "--design", design_file, "--duration", "0.05",
                              "--csv", csv], capsys)
    assert code == 0, err
    assert csv.read_text().startswith("t") or "," in csv.read_text().splitlines()[0]


def test_export_refuses_foreign_folder_and_keeps_manifest_true(tmp_path, capsys, design_file):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    code, _, err = run_cli(["export", "--lang", "c", "--out", out, "--design", design_file],
                           capsys)
    one_line_error(code, err, "notes.txt", "--force")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # nothing written
    code, _, err = run_cli(["export", "--lang", "c", "--out", out, "--design", design_file,
                            "--force", "--vectors", "1"], capsys)
    assert code == 0, err
    assert (out / "notes.txt").read_text() == "mine"
    # Python into the folder of the C export: the C files go, the manifest lists what is there
    code, stdout, err = run_cli(["export", "--lang", "python", "--out", out, "--design",
                                 design_file, "--vectors", "1", "--force"], capsys)
    assert code == 0, err
    man = json.loads((out / "manifest.json").read_text())
    on_disk = {p.name for p in out.iterdir()} - {"notes.txt"}
    assert set(man["files"]) == on_disk == {"eha_controller.py", "test_vectors.json",
                                            "manifest.json"}
    assert "removed eha_controller.c" in stdout
    # re-exporting into its own folder needs no --force
    code, _, err = run_cli(["export", "--lang", "python", "--out", tmp_path / "own",
                            "--design", design_file, "--vectors", "1"], capsys)
    code, _, err = run_cli(["export", "--lang", "c", "--out", tmp_path / "own",
                            "--design", design_file, "--vectors", "1"], capsys)
    assert code == 0, err


def test_hostile_manifest_cannot_delete_outside(tmp_path, model):
    """The manifest is read back from disk: names with paths are never acted on."""
    from eha_design.codegen.export import export_plan

    victim = tmp_path / "victim.py"
    victim.write_text("keep")
    out = tmp_path / "exp"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps(
        {"generator": {"name": "eha_design"}, "files": ["../victim.py", "manifest.json"]}))
    _, stale = export_plan(out, "c")
    assert stale == [] and victim.read_text() == "keep"


def test_reproduce_refuses_foreign_folder(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("x")
    code, _, err = run_cli(["reproduce", "--out", tmp_path], capsys)
    one_line_error(code, err, "thesis.tex", "--force")


# --------------------------------------------------------------------------- options, bounds


@pytest.mark.parametrize("argv", [["simulate", "--seed", "-1"], ["optimise", "--seed", "-1"],
                                  ["simulate", "--seed", "x"], ["sweep", "--seed", "-1"],
                                  ["sweep", "--runs", "0"], ["sweep", "--workers", "-2"],
                                  ["sweep", "--chunk", "1.5"], ["sweep", "--confidence", "1"]])
def test_bad_option_values_rejected_in_one_line(argv, capsys, monkeypatch):
    import eha_design.model.params as params

    def computed(*_a, **_k):
        raise AssertionError("the model was loaded before the options were checked")

    monkeypatch.setattr(params, "load_model", computed)
    code, _, err = run_cli(argv, capsys)
    one_line_error(code, err, argv[1])


def test_simulate_bounds_and_references(capsys, design_file):
    d = ["--design", design_file]
    cases = [
        (["--substeps", "1000"], "--substeps 1000"),
        (["--substeps", "0"], "--substeps 0"),
        # 5 ms in 1 substep: |lambda| h far beyond RK4's stability radius on the drive loops
        (["--substeps", "1"], "unstable for RK4"),
        (["--duration", "1e9"], "GiB"),
        (["--duration", "nan"], "--duration"),
        (["--duration", "0"], "--duration"),
        (["--controller", "open-loop", "--reference", "step:0.05"], "voltage:VOLTS"),
        (["--reference", "voltage:10"], "open loop only"),
        (["--reference", "sine:0.01:1e9"], "Nyquist"),
        (["--reference", "sine:0.01:100"], "Nyquist"),
    ]
    for argv, needle in cases:
        code, _, err = run_cli(["simulate", *d, *argv], capsys)
        one_line_error(code, err, needle)


def test_optimise_sine_above_nyquist_refused(capsys, design_file):
    code, _, err = run_cli(["optimise", "--design", design_file, "--scenarios",
                            "0.005,sine:0.01:150"], capsys)
    one_line_error(code, err, "Nyquist", "150 Hz")


def test_memory_estimate_matches_allocation(design_file):
    """The estimate is an upper bound of what a run holds: compare with the arrays of a real
    result (states, outputs, reference) for 0.5 s."""
    import numpy as np

    from eha_design.cli.simulate import memory_estimate
    from eha_design.controller.design import load_design
    from eha_design.model.params import load_model
    from eha_design.sim.run import simulate

    design = load_design(design_file)
    res = simulate(load_model("wang2021"), "dvsmc", 0.01, 0.5, design, backend="casadi")
    held = sum(v.nbytes for v in vars(res).values() if isinstance(v, np.ndarray))
    held += sum(v.nbytes for v in res.outputs.values())
    est = memory_estimate(0.5, design.sample_time)
    assert held <= est <= 20 * held  # an upper bound, and not absurdly loose


def test_open_loop_limit_excursion_flagged(capsys, design_file):
    """100 V open loop draws ~48 A against the 30 A limit: flagged (not silent)."""
    code, out, err = run_cli(["simulate", "--design", design_file, "--controller", "open-loop",
                              "--reference", "voltage:100", "--duration", "0.3", "--json"],
                             capsys)
    assert code == 0, err
    exc = json.loads(out)["limit_excursions"]
    assert any("current" in e and "current_limit 30 A" in e for e in exc), exc
    code, out, err = run_cli(["simulate", "--design", design_file, "--controller", "open-loop",
                              "--reference", "voltage:100", "--duration", "0.3"], capsys)
    assert "motor voltage [V]" in out and "limit exceeded: current" in out


# --------------------------------------------------------------------------- signals, pipes


def test_broken_pipe_is_quiet():
    p = subprocess.Popen([sys.executable, "-m", "eha_design", "derive", "wang2021"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    p.stdout.readline()
    p.stdout.close()  # as `| head -1` does
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) in (0, 141) and err == ""


def _interrupt_when(argv, marker: str, tmp_path, stream: str = "stderr"
                    ) -> subprocess.CompletedProcess:
    """Start ``eha-design ARGV``, send SIGINT once ``marker`` shows on ``stream``; the
    returned stderr includes what was read while waiting."""
    p = subprocess.Popen([sys.executable, "-m", "eha_design", *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=tmp_path, text=True)
    watched = getattr(p, stream)
    seen = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 300:
        line = watched.readline()
        if not line:
            break
        seen.append(line)
        if marker in line:
            time.sleep(0.5)
            p.send_signal(signal.SIGINT)
            break
    out, err = p.communicate(timeout=300)
    if stream == "stderr":
        err = "".join(seen) + err
    return subprocess.CompletedProcess(argv, p.returncode, out, err)


def test_sigint_during_optimise(tmp_path, design_file):
    r = _interrupt_when(["optimise", "wang2021", "--design", str(design_file), "--scenarios",
                         "0.005,0.05", "--horizon", "1", "--starts", "3"], "solver ready",
                        tmp_path)
    assert r.returncode == 130, r.stderr[-2000:]
    tail = [ln for ln in r.stderr.replace("\r", "\n").splitlines() if ln.strip()][-1]
    assert tail == "eha-design optimise: interrupted" and "Traceback" not in r.stderr


def test_sigint_during_reproduce(tmp_path):
    r = _interrupt_when(["reproduce", "--quick", "--out", str(tmp_path / "o")], "[1/",
                        tmp_path, stream="stdout")
    assert r.returncode == 130, r.stderr[-2000:]
    assert r.stderr.strip().splitlines()[-1] == "eha-design reproduce: interrupted"
    assert "Traceback" not in r.stderr


def test_recording_end_stops_passes_other_warnings_on():
    """Recording a run's end stops (simulate, check, reproduce) never swallows another
    warning, e.g. the compiled-code cache's or the missing compiler's, even when the run
    raises."""
    import warnings

    from eha_design.codegen.compile import CacheWarning
    from eha_design.sim.run import EndStopWarning, recording_end_stops

    with warnings.catch_warnings(record=True) as outer:
        warnings.simplefilter("always")
        with recording_end_stops() as notes:
            warnings.warn("left the stroke", EndStopWarning, stacklevel=1)
            warnings.warn("cache not usable", CacheWarning, stacklevel=1)
        with pytest.raises(ZeroDivisionError), recording_end_stops() as notes2:
            warnings.warn("second", CacheWarning, stacklevel=1)
            _ = 1 / 0
    assert notes == ["left the stroke"] and notes2 == []
    assert [str(w.message) for w in outer] == ["cache not usable", "second"]


@pytest.mark.parametrize("argv, needle", [
    (["--grid", "dvsmc.xi_max=0.5,1", "--heatmap", "nonsense", "--out", "OUT"],
     "--heatmap 'nonsense'"),
    (["--grid", "dvsmc.xi_max=0.5,1", "--heatmap", "yield"], "--out"),
    (["--heatmap", "yield", "--out", "OUT"], "design grid"),
    # 1e7 s at 200 Hz is 2e9 samples per run (about 1 TB): refused from the estimate
    (["--duration", "1e7"], "--duration"),
    (["--runs", "100000000000", "--param", "load.mass=pct:5"], "--runs"),
])
def test_sweep_refuses_before_running(argv, needle, tmp_path, capsys, monkeypatch):
    """Options a sweep cannot honour end in one line before any run (no Dask cluster is
    started: run_sweep is never reached)."""
    import eha_design.sweep as sweep_pkg

    def started(*_a, **_k):
        raise AssertionError("the sweep started")

    monkeypatch.setattr(sweep_pkg, "run_sweep", started)
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    code, _, err = run_cli(["sweep", "--workers", "1", "--no-progress", *argv], capsys)
    one_line_error(code, err, needle)


def test_sweep_unreachable_scheduler_is_one_line(tmp_path):
    # a port nobody listens on; Dask's connect timeout shortened to keep the test cheap
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    r = subprocess.run([sys.executable, "-m", "eha_design", "sweep", "--scheduler",
                        "tcp://127.0.0.1:9", "--no-progress"], capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=300)
    one_line_error(r.returncode, r.stderr, "--scheduler", "cannot connect")
