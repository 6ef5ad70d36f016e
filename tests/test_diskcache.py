"""The on-disk cache of derivations (eha_design.diskcache) and what it buys the command line.

Truths: a build function that counts its calls; a fresh process (subprocess) whose
``sys.modules`` shows whether SymPy / python-control were needed; the output of a command with
a cold cache against the same command with a warm one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from eha_design import diskcache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EHA_DESIGN_CACHE", str(tmp_path))
    diskcache.clear_memory()
    yield tmp_path / "derive"
    diskcache.clear_memory()


def test_second_process_reads_the_entry_instead_of_building(cache):
    calls = []

    def build():
        calls.append(1)
        return {"value": 42.0}

    assert diskcache.cached("t", (1, "a"), build) == {"value": 42.0}
    diskcache.clear_memory()  # as a new process would start
    assert diskcache.cached("t", (1, "a"), build) == {"value": 42.0}
    assert len(calls) == 1
    assert diskcache.cached("t", (2, "a"), build) == {"value": 42.0}  # other inputs: rebuilt
    assert len(calls) == 2


def test_a_corrupt_entry_is_rebuilt(cache):
    diskcache.cached("t", 3, lambda: 1.0)
    [entry] = cache.glob("t-*.pkl")
    entry.write_bytes(b"not a pickle")
    diskcache.clear_memory()
    assert diskcache.cached("t", 3, lambda: 2.0) == 2.0  # rebuilt, then rewritten
    diskcache.clear_memory()
    assert diskcache.cached("t", 3, lambda: 3.0) == 2.0


def test_a_code_change_invalidates(cache, monkeypatch):
    diskcache.cached("t", 4, lambda: "old")
    diskcache.clear_memory()
    monkeypatch.setattr(diskcache, "_FINGERPRINT", ["another version of the code"])
    assert diskcache.cached("t", 4, lambda: "new") == "new"


def test_disk_layer_can_be_turned_off(cache, monkeypatch):
    monkeypatch.setenv("EHA_DESIGN_DISK_CACHE", "0")
    diskcache.cached("t", 5, lambda: 1)
    assert not cache.exists() or not list(cache.glob("t-*.pkl"))


_PROBE = """
import io, contextlib, json, sys
from eha_design.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    code = main(sys.argv[1:])
print(json.dumps({"code": code, "out": buf.getvalue(),
                  "sympy": "sympy" in sys.modules, "control": "control" in sys.modules}))
"""


def _cli(args, env):
    proc = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True,
                          text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.splitlines()[-1])


def test_warm_command_line_skips_the_derivation(tmp_path):
    env = {**os.environ, "EHA_DESIGN_CACHE": str(tmp_path)}
    cold = _cli(["info", "wang2021", "--json"], env)
    warm = _cli(["info", "wang2021", "--json"], env)
    assert cold["code"] == warm["code"] == 0
    assert json.loads(warm["out"]) == json.loads(cold["out"])
    assert cold["sympy"] and not warm["sympy"] and not warm["control"]
    args = ["simulate", "wang2021", "--duration", "0.3", "--json"]
    cold = _cli(args, env)
    warm = _cli(args, env)
    assert json.loads(warm["out"]) == json.loads(cold["out"])
    assert cold["control"] and not warm["control"]  # the default design was not re-tuned
    # the simulator's constants and numeric helpers live in SymPy-free modules
    # (eha_design.model.numeric, eha_design.controller.numeric): a warm simulate needs no SymPy
    assert cold["sympy"] and not warm["sympy"]
