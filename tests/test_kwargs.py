"""Every function that takes ``**kwargs`` rejects an unknown keyword, by name (after
python-control's ``kwargs_test.py``): a typo must not pass silently or surface deep inside.

:func:`test_every_kwargs_function_is_listed` finds the functions by inspection, so a new one
fails until it is added to :data:`CALLS` with a call that proves its check.
"""

import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import eha_design
from eha_design.controller.design import PIDGains
from eha_design.model.params import load_model
from eha_design.sim import run


def _public_kwargs_functions():
    found = set()
    for info in pkgutil.walk_packages(eha_design.__path__, "eha_design."):
        if info.name.startswith(("eha_design.cli", "eha_design.__main__")):
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            members = [(name, obj)] if inspect.isfunction(obj) else [
                (f"{name}.{m}", f) for m, f in vars(obj).items()
                if inspect.isfunction(f) and not m.startswith("_")] if inspect.isclass(obj) else []
            for qual, f in members:
                if any(p.kind is p.VAR_KEYWORD for p in inspect.signature(f).parameters.values()):
                    found.add(f"{module.__name__}.{qual}")
    return found


@pytest.fixture(scope="module")
def model():
    return load_model("wang2021")


def _result(model):
    from eha_design.sim.results import SimResult

    t = np.arange(5) * 0.005
    return SimResult(time=t, states=np.zeros((5, 2)), state_names=("x", "v"),
                     reference=np.full(5, 0.01), outputs={}, flags={}, events=[],
                     meta={"sample_time": 0.005})


#: qualified name -> a call with an unknown keyword ``nope``.
CALLS = {
    "eha_design.sim.run.simulate": lambda m: run.simulate(m, "pid", 0.01, duration=0.01, nope=1),
    "eha_design.sim.run.simulate_batch": lambda m: run.simulate_batch(m, "pid", 0.01, nope=1),
    "eha_design.sim.results.SimResult.metrics": lambda m: _result(m).metrics(nope=1),
    "eha_design.sim.results.SimResult.plot": lambda m: _result(m).plot(nope=1),
    "eha_design.verify.checks.require_valid": lambda m: _checks().require_valid(m, _design(),
                                                                                nope=1),
    "eha_design.controller.design.Design.replace": lambda m: _design().replace(nope=1),
    "eha_design.tuning.cascade.CascadeTargets.replace": lambda m: __import__(
        "eha_design.tuning.cascade", fromlist=["x"]).CascadeTargets().replace(nope=1),
    "eha_design.optimise.config.OptimiseConfig.replace": lambda m: __import__(
        "eha_design.optimise.config", fromlist=["x"]).config_for(m).replace(nope=1),
    "eha_design.sim.results.BatchResult.metrics": lambda m: _batch().metrics(nope=1),
    "eha_design.sim.results.BatchResult.plot": lambda m: _batch().plot(nope=1),
    "eha_design.study.reproduction.Runs.run": lambda m: importlib.import_module(
        "eha_design.study.reproduction").Runs(m).run("x", "pid", 0.01, duration=0.01, nope=1),
    "eha_design.verify.checks.check_all": lambda m: _checks().check_all(m, _design(), nope=1),
    "eha_design.verify.checks.check_design": lambda m: _checks().check_design(m, _design(),
                                                                              nope=1),
    "eha_design.verify.closed_loop.closed_loop_checks": lambda m: _loop().closed_loop_checks(
        m, _design(), nope=1),
    "eha_design.verify.closed_loop.linearise_loop": lambda m: _loop().linearise_loop(
        m, _design(), "dvsmc", nope=1),
    "eha_design.verify.closed_loop.loop_step": lambda m: _loop().loop_step(
        m, _design(), "dvsmc", 0.05, nope=1),
    "eha_design.verify.closed_loop.verification_runs": lambda m: _loop().verification_runs(
        m, _design(), "dvsmc", nope=1),
    "eha_design.sweep.run.SweepResult.design_yields": lambda m: __import__(
        "eha_design.sweep.run", fromlist=["x"]).SweepResult(
        spec=None, columns={}, wall_s=0.0, workers=1, grid_points=[0]).design_yields(nope=1),
}


def _checks():
    return importlib.import_module("eha_design.verify.checks")


def _loop():
    return importlib.import_module("eha_design.verify.closed_loop")


def _batch():
    from eha_design.sim.results import BatchResult

    return BatchResult(np.zeros(2), np.zeros((1, 2, 3)), np.zeros((1, 2, 3)),
                       lambda k: _result(None))


def _design():
    from eha_design.controller.design import Design, DVSMCGains, ObserverGains, SMCGains

    return Design(DVSMCGains(20.0, 0.0, 1.0, 1e4, 1.0, 1.0), SMCGains(20.0, 0.7, 1.0, 1.0),
                  ObserverGains(80.0), PIDGains(1.0), PIDGains(0.05), PIDGains(3.0))


def test_every_kwargs_function_is_listed():
    assert _public_kwargs_functions() == set(CALLS)


@pytest.mark.parametrize("name", sorted(CALLS))
def test_unknown_keyword_is_rejected_by_name(name, model):
    with pytest.raises(TypeError, match="nope"):
        CALLS[name](model)


@pytest.mark.parametrize("function", [run.simulate, run.simulate_batch])
def test_simulate_rejects_a_typo_before_any_work(function, model, monkeypatch):
    # 0.1.0: "prepare() got an unexpected keyword argument", after the default design was tuned.
    def work(*_a, **_k):
        raise AssertionError("work started before the options were checked")

    monkeypatch.setattr("eha_design.tuning.resolve.design_for", work)
    monkeypatch.setattr(run, "prepare", work)
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'n_sbu'; did you mean "
                                        r"'n_sub'\?"):
        function(model, "dvsmc", 0.05, n_sbu=4)
    assert "n_sub" in run.RUN_OPTIONS and "law" in run.RUN_OPTIONS
