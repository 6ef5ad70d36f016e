"""The exported cascade controller step (CasADi-generated C99): compiled and called through
ctypes, against the CasADi VM, the Python callable, the test vectors and the simulation."""

import ctypes
import importlib.util
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from eha_design.codegen import export as ex
from eha_design.codegen.cascade import N_IN, N_OUT, random_inputs
from eha_design.controller import laws as L
from eha_design.controller.cascade_design import cascade_data, cascade_model
from eha_design.controller.cascade_law import KALMAN_UNITS, NK
from eha_design.sim.graph import IDX, KF
from eha_design.sim.run import prepare, simulate, substeps_for
from eha_design.tuning.defaults import default_design

GCC_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
NAMES = ("eha_dvsmc_cascade_step", "eha_smc_cascade_step")


@pytest.fixture(scope="module", params=["wang2021", "valve_actuator_spring"])
def model(request):
    """The shipped default model (horizon 3) and the valve actuator, whose default design
    predicts over 5 samples: the exported step is the same code for any horizon."""
    from eha_design.model.params import load_model

    return load_model(request.param)


@pytest.fixture(scope="module")
def design(model):
    d = default_design(model)
    assert d.law == "cascade"
    return d


def test_the_exported_designs_span_horizons(model, design):
    """Coverage guard: the two models keep exporting different horizons (if the default
    design's grid changes its choice, pick another model here)."""
    expected = {"wang2021": 3, "valve_actuator_spring": 5}
    assert design.cascade.horizon == expected[model.path.stem]


@pytest.fixture(scope="module")
def exported(model, design, tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    out = tmp_path_factory.mktemp("export_cascade")
    paths = ex.export(model, design, "c", out, n_vectors=10)
    # the exact flags of the issue, then a shared object for ctypes
    subprocess.run(["gcc", *GCC_FLAGS, "-c", "eha_controller.c", "-o", "plain.o"], cwd=out,
                   check=True, capture_output=True, text=True)
    subprocess.run(["gcc", *GCC_FLAGS, "-fPIC", "-c", "eha_controller.c", "-o", "pic.o"],
                   cwd=out, check=True, capture_output=True, text=True)
    subprocess.run(["gcc", "-shared", "pic.o", "-lm", "-o", "libeha.so"], cwd=out, check=True,
                   capture_output=True, text=True)
    lib = ctypes.CDLL(str(out / "libeha.so"))
    fns = {n: f for n, f in ex.python_functions(model, design).items() if n in NAMES}
    return {"dir": out, "paths": paths, "lib": lib, "fns": fns}


def _c_call(exported, name, x, fill=-12345.0):
    f = getattr(exported["lib"], name)
    f.restype = ctypes.c_int
    inp = (ctypes.c_double * N_IN)(*x)
    out = (ctypes.c_double * N_OUT)(*([fill] * N_OUT))
    return f(inp, out), np.array(out[:])


def _vm(fn, x):
    """The core CasADi function (CasADi VM) with the numbers passed as inputs."""
    x = np.asarray(x, dtype=float)
    args = [np.asarray(c.value, dtype=float) for c in fn.constants.values()]
    u, s, xh = fn.core(x[0:4], x[4:7], x[7:7 + NK], x[7 + NK], *args)
    return np.concatenate([np.ravel(np.asarray(u)), np.ravel(np.asarray(s)),
                           np.ravel(np.asarray(xh))])


def _assert_close(a, b, rel):
    """``|a - b| <= rel * max(|b|, the largest |b| of its column)``: relative, with the column's
    magnitude as the floor for entries near 0 (each column is one signal, in its unit)."""
    a, b = np.atleast_2d(np.asarray(a, dtype=float)), np.atleast_2d(np.asarray(b, dtype=float))
    scale = np.maximum(np.abs(b), np.abs(b).max(axis=0))
    assert np.all(np.abs(a - b) <= rel * scale), np.max(np.abs(a - b) / scale)


def _inputs(exported, name, seed=2026):
    """The test vectors of the export and 100 seeded random inputs."""
    vec = json.loads(exported["paths"]["test_vectors"].read_text())
    rows = [r["in"] for r in vec["functions"][name]]
    return rows + random_inputs(exported["fns"][name], np.random.default_rng(seed), 100)


def test_generated_c_compiles_and_exports_only_prefixed_symbols(exported):
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not installed")
    res = subprocess.run([nm, "-g", "--defined-only", "plain.o"], cwd=exported["dir"],
                         check=True, capture_output=True, text=True)
    symbols = [ln.split()[-1] for ln in res.stdout.splitlines() if ln.strip()]
    assert set(NAMES) <= set(symbols)
    # CasADi's helpers are static; what it exports is prefixed, so the two steps (and the
    # SymPy-exported functions) share one translation unit without a clash
    assert all(s.startswith("eha_") for s in symbols), symbols


def test_c_source_has_no_dynamic_allocation_and_refuses_fast_math(exported):
    c = exported["paths"]["c"].read_text()
    h = exported["paths"]["h"].read_text()
    assert not re.search(r"\b(malloc|calloc|realloc|free|alloca)\b", c + h)
    assert re.findall(r"#include\s*[<\"]([^>\"]+)[>\"]", c) == ["eha_controller.h", "math.h"]
    assert "__FAST_MATH__" in h
    for name in NAMES:
        assert f"int {name}(const double *in, double *out);" in h
    res = subprocess.run(["gcc", "-std=c99", "-O2", "-ffast-math", "-c", "eha_controller.c",
                          "-o", "fast.o"], cwd=exported["dir"], capture_output=True, text=True)
    assert res.returncode != 0 and "ffast-math" in res.stderr


def test_c_reproduces_the_casadi_vm_and_the_python_callable(exported):
    for name in NAMES:
        fn = exported["fns"][name]
        rows = _inputs(exported, name)
        c = []
        for x in rows:
            rc, out = _c_call(exported, name, x)
            assert rc == 0
            c.append(out)
        c = np.array(c)
        vm = np.array([_vm(fn, x) for x in rows])
        py = np.array([fn.python(x) for x in rows])
        # 1e-12 relative: the C is CasADi's own code of the same SX algorithm the VM runs, in
        # IEEE double without reassociation (-O2, no -ffast-math), so only libm's exp may
        # differ by an ulp; the Python callable binds the numbers as constants, so CasADi folds
        # some operations at build time (a few ulp), amplified at most by the law's
        # cancellations. Measured: C == VM bit for bit, Python within 3e-16.
        np.testing.assert_allclose(c, vm, rtol=1e-12, atol=0)
        _assert_close(py, vm, 1e-12)


def test_inputs_exercise_the_limits_and_the_linear_region(exported):
    """The comparison above means something only if both branches of the law occur: the
    command clipped by a drive limit, and the unconstrained least-squares command."""
    for name in NAMES:
        fn = exported["fns"][name]
        rows = _inputs(exported, name)
        consts = [np.asarray(c.value, dtype=float) for c in fn.constants.values()]
        names = fn.core.name_in()[4:]
        # limits out of reach: the unconstrained command
        loose = [np.full(c.shape, 1e30) if n in ("limits", "voltage_limit") else c
                 for n, c in zip(names, consts, strict=True)]
        clipped = 0
        for x in rows:
            x = np.asarray(x)
            u = float(fn.core(x[0:4], x[4:7], x[7:7 + NK], x[7 + NK], *consts)[0])
            u_free = float(fn.core(x[0:4], x[4:7], x[7:7 + NK], x[7 + NK], *loose)[0])
            clipped += u != u_free
        assert 0.1 * len(rows) < clipped < 0.9 * len(rows)


def test_test_vectors_reproduce_in_c(exported):
    vec = json.loads(exported["paths"]["test_vectors"].read_text())
    for name in NAMES:
        rows = vec["functions"][name]
        assert len(rows) == 10
        for r in rows:
            rc, out = _c_call(exported, name, r["in"])
            assert rc == 0
            # the vectors hold the Python callable's outputs: 1e-12 as above
            _assert_close(out, r["out"], 1e-12)


def test_c_refuses_non_finite_inputs_and_outputs_leaving_out_untouched(exported):
    name = NAMES[0]
    x = exported["fns"][name].rest.copy()
    for bad in (float("nan"), float("inf")):
        y = x.copy()
        y[5] = bad
        rc, out = _c_call(exported, name, y)
        assert rc == 1 and np.all(out == -12345.0)
    y = x.copy()
    y[7] = 1e308  # a finite position estimate whose products overflow (sigma = nan)
    rc, out = _c_call(exported, name, y)
    assert rc == 2 and np.all(out == -12345.0)
    with pytest.raises(ValueError, match="not finite"):
        exported["fns"][name].python(y)
    with pytest.raises(ValueError, match="inputs must be finite"):
        exported["fns"][name].python([float("nan")] * N_IN)


def test_baked_numbers_are_the_simulation_numbers(exported, model, design):
    """The C arrays hold exactly (repr: 17 digits) what simulate() feeds the same law."""
    c = exported["paths"]["c"].read_text()

    def array(cname):
        m = re.search(rf"static const double {cname}\[(\d+)\] = \{{([^}}]*)\}};", c)
        vals = [float(v) for v in m.group(2).split(",")]
        assert len(vals) == int(m.group(1))
        return np.array(vals)

    np.testing.assert_array_equal(array("EHA_CASCADE_DATA"),
                                  cascade_data(model, design, filtered=True))
    for kind in ("dvsmc", "smc"):
        np.testing.assert_array_equal(array(f"EHA_{kind.upper()}_CASCADE_GAINS"),
                                      L.gain_vector(design, kind))
    m = model.motor
    np.testing.assert_array_equal(array("EHA_CASCADE_LIMITS"),
                                  [m.bus_voltage / m.back_emf_constant, m.current_limit])
    np.testing.assert_array_equal(array("EHA_CASCADE_KP_SPEED"), [design.speed_loop.kp])
    np.testing.assert_array_equal(array("EHA_CASCADE_VOLTAGE_LIMIT"), [m.bus_voltage])
    np.testing.assert_array_equal(array("EHA_CASCADE_KP_CURRENT"), [design.current_loop.kp])
    np.testing.assert_array_equal(array("EHA_CASCADE_MOVE_WEIGHT"),
                                  [design.cascade.move_weight])


def test_manifest_describes_the_cascade_steps(exported):
    man = json.loads(exported["paths"]["manifest"].read_text())
    by_name = {f["name"]: f for f in man["functions"]}
    assert "eha_dvsmc_law" in by_name and "eha_eso_step" in by_name  # the SymPy exports stay
    for name in NAMES:
        f = by_name[name]
        assert len(f["inputs"]) == N_IN and len(f["outputs"]) == N_OUT
        assert [p["unit"] for p in f["inputs"][7:7 + NK]] == list(KALMAN_UNITS)
        assert [p["unit"] for p in f["outputs"][2:]] == list(KALMAN_UNITS)
        assert [p["unit"] for p in f["inputs"][4:7]] == ["m", "rad/s", "A"]
        assert all(p["meaning"] for p in f["inputs"] + f["outputs"])
        assert f["data_layout"]["Phi"]["shape"] == [NK, NK + 1]


def test_python_export_module_reproduces_the_vectors(model, design, tmp_path):
    paths = ex.export(model, design, "python", tmp_path, n_vectors=3)
    spec = importlib.util.spec_from_file_location("eha_controller_cascade", paths["python"])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    vec = json.loads(paths["test_vectors"].read_text())
    for name in NAMES:
        for r in vec["functions"][name]:
            # the module calls the serialized core with the numbers as inputs (the VM path):
            # 1e-12 against the bound callable's vectors, as above
            _assert_close(getattr(mod, name)(r["in"]), r["out"], 1e-12)


@pytest.mark.parametrize("kind", ["dvsmc", "smc"])
def test_exported_step_in_closed_loop_reproduces_simulate(exported, model, design, kind):
    """Iterate the compiled step against the controller's own exact ZOH model and compare with
    simulate() of the same design (0.5 %-of-stroke step: no limit, the loop stays linear).

    The ZOH model is exact for the linear cascade; simulate() integrates the same plant by RK4,
    whose global error falls as h^4. So the discrepancy must shrink ~16x when the substeps
    double (a fault of the exported step would not shrink), and at 4x the default substeps it
    is measured at 9e-7 of the step (the default count gives 3e-4: RK4's error, 0.16 um)."""
    step = 0.005 * model.cylinder.stroke
    duration = 40 * design.sample_time
    pr = prepare(model, kind, step, duration, design)
    cmod = cascade_model(model, design)
    X = np.asarray(pr.xc0[KF], dtype=float).copy()
    # the random vectors' rest state is simulate()'s initial Kalman estimate (same equilibrium)
    np.testing.assert_allclose(exported["fns"][f"eha_{kind}_cascade_step"].rest[7:7 + NK], X,
                               rtol=1e-12, atol=0)
    xh, u_prev = X.copy(), float(pr.xc0[IDX["previous_u_star"]])
    xs, us = [], []
    for ref in pr.ref:
        rc, out = _c_call(exported, f"eha_{kind}_cascade_step", [*ref, *(cmod.C @ X), *xh,
                                                                  u_prev])
        assert rc == 0
        u, xh = out[0], out[2:]
        xs.append(X[0])
        us.append(u)
        X = cmod.Phi @ X + cmod.Gamma * u + cmod.gamma0
        u_prev = u
    n0 = substeps_for(model, design)
    err = {}
    for n_sub in (2 * n0, 4 * n0):
        r = simulate(model, kind, step, duration, design, n_sub=n_sub, backend="casadi")
        assert not r.flags["current_limited"].any()
        err[n_sub] = (np.abs(np.array(xs) - r.state("x")).max(),
                      np.abs(np.array(us) - r.outputs["u_star"]).max())
    assert xs[-1] > 0.5 * step  # the step is under way: the comparison covers a transient
    for q in range(2):
        assert err[4 * n0][q] < err[2 * n0][q] / 8  # fourth order (16x), with margin
    assert err[4 * n0][0] < 5e-6 * step
