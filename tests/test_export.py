"""The C99 and Python export: compiled C vs the Python callables, test vectors, manifest."""

import importlib.util
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from eha_design import export as ex
from eha_design import laws as L
from eha_design.design import Design, DVSMCGains, ObserverGains, PIDGains, SMCGains
from eha_design.errors import DesignError
from eha_design.observer import eso_discrete, observer_gains

GCC_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
NAMES = ["eha_dvsmc_law", "eha_smc_law", "eha_dvsmc_sampled_law", "eha_smc_sampled_law",
         "eha_eso_rhs", "eha_eso_step"]

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "eha_controller.h"

typedef int (*fn_t)(const double *, double *);
static const struct { const char *name; fn_t fn; } TABLE[] = {
%s
};

int main(int argc, char **argv)
{
    double in[64], out[64];
    int n_in, n_out, k;
    size_t j;
    fn_t fn = NULL;
    if (argc != 4) return 99;
    n_in = atoi(argv[2]);
    n_out = atoi(argv[3]);
    for (j = 0; j < sizeof TABLE / sizeof TABLE[0]; ++j)
        if (strcmp(TABLE[j].name, argv[1]) == 0) fn = TABLE[j].fn;
    if (fn == NULL) return 98;
    for (;;) {
        for (k = 0; k < n_in; ++k)
            if (scanf("%%lf", &in[k]) != 1) return 0;
        for (k = 0; k < n_out; ++k) out[k] = -12345.0;
        printf("%%d", fn(in, out));
        for (k = 0; k < n_out; ++k) printf(" %%.17g", out[k]);
        printf("\n");
    }
}
"""


def _design(variant="model", reaching="sat"):
    return Design(DVSMCGains(omega_n=15.0, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=0.5,
                             phi=0.02, reaching=reaching, k_exp=3.0),
                  SMCGains(omega_n=15.0, xi=0.707, epsilon=0.5, phi=0.02, reaching=reaching,
                           k_exp=3.0),
                  ObserverGains(omega0=60.0, variant=variant), PIDGains(kp=1e4),
                  PIDGains(kp=0.05), PIDGains(kp=3.0))


@pytest.fixture(scope="module", params=[("model", "sat"), ("integrator", "exponential")])
def exported(request, model, tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    variant, reaching = request.param
    design = _design(variant, reaching)
    out = tmp_path_factory.mktemp(f"export_{variant}")
    paths = ex.export(model, design, "c", out)
    fns = ex.python_functions(model, design)
    table = "\n".join(f'    {{"{n}", {n}}},' for n in fns)
    (out / "driver.c").write_text(DRIVER % table)
    for src in ("eha_controller.c", "driver.c"):
        subprocess.run(["gcc", *GCC_FLAGS, "-c", src, "-o", src[:-2] + ".o"], cwd=out,
                       check=True, capture_output=True, text=True)
    subprocess.run(["gcc", "eha_controller.o", "driver.o", "-lm", "-o", "driver"], cwd=out,
                   check=True, capture_output=True, text=True)
    return {"dir": out, "paths": paths, "fns": fns, "design": design}


def _run_c(exported, fn, rows):
    text = "\n".join(" ".join(repr(float(v)) for v in r) for r in rows) + "\n"
    res = subprocess.run([str(exported["dir"] / "driver"), fn.name, str(len(fn.inputs)),
                          str(len(fn.outputs))], input=text, capture_output=True, text=True,
                         check=True)
    lines = [ln.split() for ln in res.stdout.strip().splitlines()]
    return [int(ln[0]) for ln in lines], np.array([[float(v) for v in ln[1:]] for ln in lines])


def _random_inputs(fn, rng, n):
    return [[rng.uniform(*ex._RANGES[p.name]) for p in fn.inputs] for _ in range(n)]


def test_c_matches_python_and_casadi_on_random_inputs(exported):
    rng = np.random.default_rng(12)
    assert sorted(exported["fns"]) == sorted(NAMES)
    for fn in exported["fns"].values():
        rows = _random_inputs(fn, rng, 200)
        codes, c_out = _run_c(exported, fn, rows)
        py = np.array([fn.python(r) for r in rows])
        ca_out = np.array([np.array(fn.casadi(r)).ravel() for r in rows])
        assert codes == [0] * len(rows)
        # 1e-12 relative: same expressions and operations in C and Python (ulp-level
        # differences only, e.g. pow vs **, amplified by the cancellation inside the laws)
        np.testing.assert_allclose(c_out, py, rtol=1e-12, atol=0)
        np.testing.assert_allclose(ca_out, py, rtol=1e-12, atol=1e-12 * np.abs(py).max())


def test_c_rejects_non_finite_inputs_and_leaves_out_untouched(exported):
    fn = exported["fns"]["eha_dvsmc_law"]
    codes, out = _run_c(exported, fn, [[0.01, 0, 0, 0, float("nan"), 0, 0, 0],
                                       [float("inf"), 0, 0, 0, 0, 0, 0, 0]])
    assert codes == [1, 1]
    assert np.all(out == -12345.0)
    with pytest.raises(ValueError, match="inputs must be finite"):
        fn.python([0.01, 0, 0, 0, float("nan"), 0, 0, 0])


def test_test_vectors_reproduce_in_python_and_in_c(exported):
    vec = json.loads(exported["paths"]["test_vectors"].read_text())
    assert sorted(vec["functions"]) == sorted(NAMES)
    for name, rows in vec["functions"].items():
        fn = exported["fns"][name]
        ins = [r["in"] for r in rows]
        expected = np.array([r["out"] for r in rows])
        np.testing.assert_array_equal(np.array([fn.python(x) for x in ins]), expected)
        codes, c_out = _run_c(exported, fn, ins)
        assert codes == [0] * len(ins)
        np.testing.assert_allclose(c_out, expected, rtol=1e-12, atol=0)


def test_exported_laws_and_eso_agree_with_the_library(exported, model):
    """Second path: the library's own numeric law (law_numeric) and scipy ESO step."""
    design, fns = exported["design"], exported["fns"]
    variant = design.observer.variant
    rng = np.random.default_rng(13)
    law = L.law_casadi("dvsmc", with_params=False, model=model, design=design)
    sampled = L.sampled_law_casadi("smc", design.smc.reaching, variant, design.sample_time,
                                   with_params=False, model=model, design=design)
    cm = L.model_coefficients(model)
    d = eso_discrete(variant, design.sample_time, cm, observer_gains(design.observer, cm))
    for _ in range(20):
        x = _random_inputs(fns["eha_dvsmc_law"], rng, 1)[0]
        np.testing.assert_allclose(fns["eha_dvsmc_law"].python(x), np.array(law(x)).ravel(),
                                   rtol=1e-12)
        np.testing.assert_allclose(fns["eha_smc_sampled_law"].python(x),
                                   np.array(sampled(x)).ravel(), rtol=1e-12)
        e = _random_inputs(fns["eha_eso_step"], rng, 1)[0]
        np.testing.assert_allclose(fns["eha_eso_step"].python(e), d.step(e[:4], e[5], e[4]),
                                   rtol=1e-12, atol=1e-12 * max(abs(v) for v in e))


def test_manifest_lists_every_function_with_units(exported):
    man = json.loads(exported["paths"]["manifest"].read_text())
    assert man["files"].count("manifest.json") == 1
    header = exported["paths"]["h"].read_text()
    assert [f["name"] for f in man["functions"]] == list(exported["fns"])
    for f in man["functions"]:
        assert f"int {f['name']}(const double *in, double *out);" in header
        assert [p["index"] for p in f["inputs"]] == list(range(len(f["inputs"])))
        assert all(p["unit"] and p["meaning"] for p in f["inputs"] + f["outputs"])
        assert all(np.isfinite(c["value"]) for c in f["constants"])
    assert man["design"]["observer"]["variant"] == exported["design"].observer.variant
    assert man["generator"]["name"] == "eha_design"


def test_c_source_uses_only_math_h_and_no_allocation(exported):
    src = exported["paths"]["c"].read_text() + exported["paths"]["h"].read_text()
    assert re.findall(r"#include\s*[<\"]([^>\"]+)[>\"]", src) == ["eha_controller.h", "math.h"]
    assert not re.search(r"\b(malloc|calloc|realloc|free|alloca)\s*\(", src)


def test_python_export_module_reproduces_the_vectors(model, tmp_path):
    design = _design("model", "sign")
    paths = ex.export(model, design, "python", tmp_path, n_vectors=5)
    spec = importlib.util.spec_from_file_location("eha_controller_test", paths["python"])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    vec = json.loads(paths["test_vectors"].read_text())
    for name, rows in vec["functions"].items():
        for r in rows:
            # 1e-13: the module and the lambdified callable print the same cse'd expressions
            np.testing.assert_allclose(getattr(mod, name)(r["in"]), r["out"], rtol=1e-13)
    with pytest.raises(ValueError, match="inputs must be finite"):
        mod.eha_smc_law([float("nan")] * 8)


def test_export_rejects_unknown_language(model, tmp_path):
    with pytest.raises(DesignError, match="export language must be one of"):
        ex.export(model, _design(), "fortran", tmp_path)
