"""Export the control laws and the ESO: Python callables, CasADi functions and C99 source.

One set of SymPy expressions per function (from :mod:`eha_design.laws` and
:mod:`eha_design.observer`, with the model coefficients, gains and ZOH matrices as named
constants) generates all three:

- a Python callable (``lambdify`` with ``math``, on the common-subexpression form),
- a ``casadi.Function`` (:func:`eha_design.symbolic.to_casadi`),
- C99 (``sympy.cse`` + ``sympy.ccode``): one ``.c``/``.h`` pair, no dynamic allocation, only
  ``<math.h>``; every function is ``int NAME(const double *in, double *out)`` and returns 0 on
  success, 1 if an input is not finite (``out`` untouched), 2 if an output is not finite.

Functions (inputs / outputs in the order listed by the manifest):

==========================  =================================================  ============
``eha_dvsmc_law``           [xd, xd1, xd2, xd3, zh1, zh2, zh3, zh4]             [u, sigma]
``eha_smc_law``             same                                                [u, sigma]
``eha_dvsmc_sampled_law``   same (exact-ZOH sampled-data law, laws.sampled_law) [u, sigma]
``eha_smc_sampled_law``     same                                                [u, sigma]
``eha_eso_step``            [zh1, zh2, zh3, zh4, y, u_obs] -> zh[k+1] (exact ZOH over Ts)
``eha_eso_rhs``             [zh1, zh2, zh3, zh4, y, u_obs] -> d zh / dt
==========================  =================================================  ============

The model coefficients, the design's gains, the ESO gains and the discrete matrices are baked in
as ``static const double`` constants (``repr`` of the float: 17 significant digits, exact).
:func:`export` writes the files with ``manifest.json`` (every function, input, output and
constant with meaning and unit, the model and design used, the generator version) and
``test_vectors.json`` (seeded random inputs and the Python outputs).

Examples
--------
>>> from eha_design.params import load_model
>>> from eha_design.design import Design, DVSMCGains, SMCGains, ObserverGains, PIDGains
>>> d = Design(DVSMCGains(omega_n=15, xi_min=0.3, xi_max=0.7, delta=1e5, epsilon=0.5,
...                       phi=0.02), SMCGains(omega_n=15, xi=0.707, epsilon=0.5, phi=0.02),
...            ObserverGains(omega0=60), PIDGains(kp=1e4), PIDGains(kp=0.05),
...            PIDGains(kp=3.0))
>>> fns = build_functions(load_model(), d)
>>> [f.name for f in fns][:2]
['eha_dvsmc_law', 'eha_smc_law']
>>> len(fns[0].python([0.01, 0, 0, 0, 0, 0, 0, -3529.0]))
2
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import sympy as sp
from sympy.printing.pycode import pycode

from .._version import __version__
from ..controller import laws as L
from ..controller import observer as ob
from ..errors import DesignError, ParameterError
from ..model.symbolic import to_casadi
from ..sanitize import c_comment_text, docstring_text, identifier

__all__ = [
    "BASENAME",
    "LANGS",
    "build_functions",
    "c_source",
    "Constant",
    "export",
    "ExportedFunction",
    "make_test_vectors",
    "manifest",
    "Port",
    "python_functions",
    "python_source",
]

LANGS = ("c", "python")
BASENAME = "eha_controller"
#: Typical magnitudes of the inputs, used for the seeded random test vectors.
_RANGES = {
    "xd": (0.0, 0.05), "xd1": (-0.1, 0.1), "xd2": (-1.0, 1.0), "xd3": (-10.0, 10.0),
    "zh1": (0.0, 0.05), "zh2": (-0.3, 0.3), "zh3": (-5.0, 5.0), "zh4": (-5000.0, 0.0),
    "y": (0.0, 0.05), "u_obs": (-500.0, 500.0),
}
_ESO_IN = (("zh1", "m", "ESO state: position estimate"),
           ("zh2", "m/s", "ESO state: velocity estimate"),
           ("zh3", "m/s^2", "ESO state: acceleration estimate"),
           ("zh4", "m/s^3", "ESO state: disturbance estimate (fd for 'model', h for "
                            "'integrator')"),
           ("y", "m", "measured piston position"),
           ("u_obs", "rad/s", "ESO input: motor speed (measured, or the command u*)"))


@dataclass(frozen=True)
class Port:
    """One entry of an input or output vector."""

    name: str
    unit: str
    meaning: str


@dataclass(frozen=True)
class Constant:
    """A number baked into the exported code."""

    c_name: str
    value: float
    unit: str
    meaning: str


@dataclass(frozen=True)
class ExportedFunction:
    """A function to export: expressions in ``input_symbols`` and constant symbols."""

    name: str
    description: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    input_symbols: tuple[sp.Symbol, ...]
    exprs: tuple[sp.Expr, ...]
    #: Constant symbol (named as in C) -> Constant.
    constants: dict
    #: ``python(in) -> list[float]``; raises ValueError on a non-finite input.
    python: Callable
    casadi: ca.Function

    def evaluate(self, inputs: Sequence[float]) -> list[float]:
        """The Python callable on one input vector."""
        return self.python(inputs)


def _make(name: str, description: str, inputs: Sequence[Port], outputs: Sequence[Port],
          input_symbols: Sequence[sp.Symbol], exprs: Sequence[sp.Expr],
          constants: dict) -> ExportedFunction:
    """Rename constant symbols to their C names and build the Python and CasADi callables."""
    rename = {sym: sp.Symbol(c.c_name, real=True) for sym, c in constants.items()}
    exprs = tuple(sp.sympify(e).xreplace(rename) for e in exprs)
    used = set().union(*(e.free_symbols for e in exprs))
    consts = {rename[s]: c for s, c in constants.items() if rename[s] in used}
    left = used - set(consts) - set(input_symbols)
    if left:
        raise RuntimeError(f"{name}: unbound symbols {sorted(map(str, left))}")
    values = {s: c.value for s, c in consts.items()}
    n_in = len(input_symbols)
    # Constants are passed as arguments (exact floats), not printed into the lambdified code.
    csyms = list(values)
    cvals = [values[s] for s in csyms]
    f = sp.lambdify([list(input_symbols), csyms], list(exprs), modules="math", cse=True)

    def python(inp):
        v = [float(x) for x in inp]
        if len(v) != n_in:
            raise ValueError(f"{name}: expected {n_in} inputs; received {len(v)}")
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"{name}: inputs must be finite; received {v!r}")
        out = [float(x) for x in f(v, cvals)]
        if not all(math.isfinite(x) for x in out):  # the C returns 2 here
            raise ValueError(f"{name}: output is not finite for inputs {v!r}: {out!r}")
        return out

    sx = ca.SX.sym("in", n_in)
    cmap = {s: sx[k] for k, s in enumerate(input_symbols)}
    cmap.update({s: float(v) for s, v in values.items()})
    cfun = ca.Function(name, [sx], [ca.vertcat(*to_casadi(exprs, cmap))], ["in"], ["out"])
    return ExportedFunction(name, description, tuple(inputs), tuple(outputs),
                            tuple(input_symbols), exprs, consts, python, cfun)


def _law_ports() -> tuple[list[Port], list[Port]]:
    ins = [Port(n, u, m) for n, u, m in zip(L.LAW_INPUT_NAMES, L.LAW_INPUT_UNITS,
                                             L.LAW_INPUT_MEANINGS, strict=True)]
    outs = [Port(n, u, m) for n, u, m in zip(L.LAW_OUTPUT_NAMES, L.LAW_OUTPUT_UNITS,
                                              L.LAW_OUTPUT_MEANINGS, strict=True)]
    return ins, outs


def _model_constants(cm) -> dict:
    names = ("g3", "A1", "A2", "A3")
    meanings = ("reduced-model input gain", "reduced-model coefficient of z1",
                "reduced-model coefficient of z2", "reduced-model coefficient of z3")
    return {s: Constant(f"EHA_{n.upper()}", float(v), u, m)
            for s, n, v, u, m in zip(L.MODEL_COEFFS, names, cm, L.MODEL_COEFF_UNITS, meanings,
                                     strict=True)}


def _gain_constants(design, kind: str, prefix: str) -> dict:
    vals = L.gain_vector(design, kind)
    return {s: Constant(f"EHA_{prefix}_{s.name.upper()}", float(v), L.GAIN_UNITS[s.name],
                        f"{kind} gain {s.name}") for s, v in zip(L.GAINS[kind], vals, strict=True)}


def build_functions(model, design) -> list[ExportedFunction]:
    """The exported functions for ``model`` and ``design`` (reaching laws and ESO variant from
    the design; sample time ``design.sample_time``).

    Raises
    ------
    DesignError
        If the design's sample time is not > 0 (from the ZOH discretisation).
    """
    cm = L.controller_coefficients(model, design)
    variant = design.observer.variant
    Ts = design.sample_time
    mconst = _model_constants(cm)
    ins, outs = _law_ports()
    fns = []
    for kind in ("dvsmc", "smc"):
        block = getattr(design, kind)
        u_expr, s_expr = L.law_expressions(kind, block.reaching, variant)
        consts = {**mconst, **_gain_constants(design, kind, kind.upper())}
        desc = (f"{'DV-SMC' if kind == 'dvsmc' else 'SMC'} law (continuous-time, derived), "
                f"reaching law '{block.reaching}', ESO variant '{variant}'")
        fns.append(_make(f"eha_{kind}_law", desc, ins, outs, L.LAW_INPUTS, (u_expr, s_expr),
                         consts))
    zv = L.zoh_vector(cm, Ts, variant)
    zoh_names = [f"EHA_ZOH_{s.name.upper()}" for s in L.ZOH_SYMBOLS]
    zconst = {s: Constant(n, float(v), "[z_i]/[z_j] or [z_i]/[u]", "exact ZOH of the reduced "
                          "model over Ts "
                          f"({'A1..A3 = 0, ' if variant == 'integrator' else ''}"
                          "z[k+1] = PHI z + GAM u + GAMD zh4)")
              for s, n, v in zip(L.ZOH_SYMBOLS, zoh_names, zv, strict=True)}
    zconst[L.TS] = Constant("EHA_TS", float(Ts), "s", "controller sample time")
    for kind in ("dvsmc", "smc"):
        block = getattr(design, kind)
        law = L.sampled_law(kind, block.reaching, L.TS)
        consts = {**zconst, **_gain_constants(design, kind, kind.upper())}
        desc = (f"{'DV-SMC' if kind == 'dvsmc' else 'SMC'} sampled-data law: u[k] on the exact "
                "ZOH of the reduced model so that sigma[k+1] = sigma[k] + Ts rate(sigma[k])"
                f"{' (gamma frozen at e[k])' if kind == 'dvsmc' else ''}, reaching law "
                f"'{block.reaching}', ESO variant '{variant}'")
        fns.append(_make(f"eha_{kind}_sampled_law", desc, ins, outs, L.LAW_INPUTS,
                         (law.u, law.sigma), consts))
    # ESO: continuous right-hand side and exact ZOH step.
    Lv = ob.observer_gains(design.observer, cm)
    eso_in = [Port(*p) for p in _ESO_IN]
    eso_syms = (*ob.ZH, ob.y, ob.u_obs)
    lconst = {s: Constant(f"EHA_ESO_L{k + 1}", float(v), ob.L_UNITS[k],
                          f"ESO scaled gain l{k + 1}/tau^{k + 1}")
              for k, (s, v) in enumerate(zip(ob.LG, Lv, strict=True))}
    fns.append(_make("eha_eso_rhs", f"ESO right-hand side d zh/dt (variant '{variant}')",
                     eso_in, [Port(f"dzh{k + 1}", f"{u}/s", f"time derivative of zh{k + 1}")
                              for k, u in enumerate(ob.ZH_UNITS)],
                     eso_syms, tuple(ob.eso_rhs(variant)), {**mconst, **lconst}))
    d = ob.eso_discrete(variant, Ts, cm, Lv)
    phi_s = sp.Matrix(4, 4, lambda i, j: sp.Symbol(f"EHA_ESO_PHI_{i + 1}{j + 1}", real=True))
    gam_s = sp.Matrix(4, 2, lambda i, j: sp.Symbol(f"EHA_ESO_GAMMA_{i + 1}{j + 1}", real=True))
    dconst = {phi_s[i, j]: Constant(phi_s[i, j].name, float(d.Phi[i, j]), "[zh_i]/[zh_j]",
                                    "ESO exact-ZOH transition matrix expm(F_o Ts)")
              for i in range(4) for j in range(4)}
    dconst.update({gam_s[i, j]: Constant(gam_s[i, j].name, float(d.Gamma[i, j]),
                                         "[zh_i]/[u_obs] (j=1) or [zh_i]/[y] (j=2)",
                                         "ESO exact-ZOH input matrix (columns u_obs, y)")
                   for i in range(4) for j in range(2)})
    step = phi_s * sp.Matrix(ob.ZH) + gam_s * sp.Matrix([ob.u_obs, ob.y])
    fns.append(_make("eha_eso_step", f"ESO exact-ZOH update zh[k+1] over Ts = {Ts:g} s with y "
                     f"and u_obs held (variant '{variant}')", eso_in,
                     [Port(f"zh{k + 1}_next", u, f"zh{k + 1} at the next sample")
                      for k, u in enumerate(ob.ZH_UNITS)], eso_syms, tuple(step), dconst))
    return fns


def python_functions(model, design) -> dict[str, ExportedFunction]:
    """:func:`build_functions` keyed by name (``.python`` and ``.casadi`` are the callables)."""
    return {f.name: f for f in build_functions(model, design)}


# --------------------------------------------------------------------------- C source


def _c_body(fn: ExportedFunction) -> str:
    repl, reduced = sp.cse(list(fn.exprs), symbols=sp.numbered_symbols("t"), optimizations=None)
    used = set().union(*(e.free_symbols for e in reduced),
                       *(e.free_symbols for _, e in repl))
    n_in, n_out = len(fn.input_symbols), len(fn.exprs)
    lines = [f"int {fn.name}(const double *in, double *out)", "{",
             "    int k;",
             f"    for (k = 0; k < {n_in}; ++k) {{",
             "        if (!isfinite(in[k])) return 1;",
             "    }",
             "    {"]
    for k, s in enumerate(fn.input_symbols):
        if s in used:
            lines.append(f"    const double {s.name} = in[{k}];")
    for s, e in repl:
        lines.append(f"    const double {s.name} = {sp.ccode(e, standard='c99')};")
    res = [f"    const double r{k} = {sp.ccode(e, standard='c99')};" for k, e in enumerate(reduced)]
    lines += res
    lines.append(f"    if (!({' && '.join(f'isfinite(r{k})' for k in range(n_out))})) return 2;")
    lines += [f"    out[{k}] = r{k};" for k in range(n_out)]
    lines += ["    }", "    return 0;", "}"]
    return "\n".join(lines)


def _c_doc(fn: ExportedFunction) -> str:
    ins = "\n".join(f" *   in[{k}]  {p.name} [{p.unit}]: {p.meaning}"
                    for k, p in enumerate(fn.inputs))
    outs = "\n".join(f" *   out[{k}] {p.name} [{p.unit}]: {p.meaning}"
                     for k, p in enumerate(fn.outputs))
    return (f"/* {fn.name}: {fn.description}.\n * Inputs:\n{ins}\n * Outputs:\n{outs}\n"
            " * Returns 0 on success, 1 if an input is not finite (out untouched), 2 if an\n"
            " * output is not finite. */")


def _header_lines(model_line: str, design) -> list[str]:
    """The generated files' header as lines; ``model_line`` is the model's name and source,
    already escaped for the target language."""
    return [f"Generated by eha_design {__version__} (sympy {sp.__version__}) -- do not edit.",
            model_line,
            f"Design: sample time {design.sample_time:g} s, ESO variant "
            f"'{design.observer.variant}', DV-SMC reaching '{design.dvsmc.reaching}', SMC "
            f"reaching '{design.smc.reaching}'.",
            "Model coefficients, gains and discrete matrices are baked in as constants;",
            "see manifest.json for every input, output and constant with its unit.",
            "C99, no dynamic allocation, only <math.h>. SI units."]


def _header_comment(model, design) -> str:
    """The C header comment; the model's name and source escaped for a comment
    (:func:`eha_design.sanitize.c_comment_text`; the exact text is in manifest.json)."""
    model_line = (f"Model: {c_comment_text(model.name)} "
                  f"({c_comment_text(model.source)}).")
    return "/* " + "\n * ".join(_header_lines(model_line, design)) + " */"


# Refuse -ffast-math: it lets the compiler assume no NaN/inf, which removes the isfinite guards.
_FAST_MATH_GUARD = ("#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && "
                    "__FINITE_MATH_ONLY__)\n"
                    "#error \"compile without -ffast-math/-ffinite-math-only: the isfinite() "
                    "guards of these functions would be removed\"\n#endif")


def c_source(functions: Sequence[ExportedFunction], model, design,
             basename: str = BASENAME) -> tuple[str, str]:
    """``(c_text, h_text)`` of the C99 export.

    Raises
    ------
    ParameterError
        If ``basename`` is not an identifier (:func:`eha_design.sanitize.identifier`).
    """
    basename = identifier(basename, "export basename")
    guard = f"{basename.upper()}_H"
    head = _header_comment(model, design)
    h = [head, f"#ifndef {guard}", f"#define {guard}", "", _FAST_MATH_GUARD, ""]
    for fn in functions:
        h += [_c_doc(fn), f"int {fn.name}(const double *in, double *out);", ""]
    h.append(f"#endif /* {guard} */")
    consts: dict[str, Constant] = {}
    for fn in functions:
        for c in fn.constants.values():
            if c.c_name in consts and consts[c.c_name].value != c.value:
                raise RuntimeError(f"constant {c.c_name} has two values")
            consts[c.c_name] = c
    c = [head, f'#include "{basename}.h"', "", "#include <math.h>", ""]
    for cc in consts.values():
        c.append(f"static const double {cc.c_name} = {cc.value!r}; /* [{cc.unit}] "
                 f"{cc.meaning} */")
    c.append("")
    for fn in functions:
        c += [_c_doc(fn), _c_body(fn), ""]
    return "\n".join(c), "\n".join(h) + "\n"


# --------------------------------------------------------------------------- Python source


def python_source(functions: Sequence[ExportedFunction], model, design) -> str:
    """A standalone Python module (only ``math``) with the same functions and constants."""
    model_line = (f"Model: {docstring_text(model.name)} "
                  f"({docstring_text(model.source)}).")
    head = "\n".join(_header_lines(model_line, design))
    out = [f'"""{head}\n\nEach function takes the input list and returns the output '
           'list; it raises ValueError on a non-finite input or output.\n"""', "",
           "import math", "",
           "#: The model's name and source, exactly as in the model file.",
           f"MODEL_NAME = {model.name!r}", f"MODEL_SOURCE = {model.source!r}", ""]
    consts: dict[str, Constant] = {}
    for fn in functions:
        consts.update({c.c_name: c for c in fn.constants.values()})
    out += [f"{c.c_name} = {c.value!r}  # [{c.unit}] {c.meaning}" for c in consts.values()]
    for fn in functions:
        repl, reduced = sp.cse(list(fn.exprs), symbols=sp.numbered_symbols("t"),
                               optimizations=None)
        used = set().union(*(e.free_symbols for e in reduced),
                           *(e.free_symbols for _, e in repl))
        body = [f"def {fn.name}(inp):", f'    """{fn.description}.', "",
                "    Inputs: " + ", ".join(f"{p.name} [{p.unit}]" for p in fn.inputs) + ".",
                "    Outputs: " + ", ".join(f"{p.name} [{p.unit}]" for p in fn.outputs) + ".",
                '    """',
                f"    if len(inp) != {len(fn.inputs)}:",
                f"        raise ValueError('{fn.name}: expected {len(fn.inputs)} inputs')",
                "    if not all(math.isfinite(v) for v in inp):",
                f"        raise ValueError('{fn.name}: inputs must be finite')"]
        body += [f"    {s.name} = float(inp[{k}])" for k, s in enumerate(fn.input_symbols)
                 if s in used]
        body += [f"    {s.name} = {pycode(e)}" for s, e in repl]
        body.append(f"    out = [{', '.join(pycode(e) for e in reduced)}]")
        body += ["    if not all(math.isfinite(v) for v in out):",
                 f"        raise ValueError('{fn.name}: output is not finite')",
                 "    return [float(v) for v in out]"]
        out += ["", ""] + body
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- files


def make_test_vectors(functions: Sequence[ExportedFunction], n: int = 20, seed: int = 20210103
                 ) -> dict:
    """Seeded random inputs (typical magnitudes) and the Python outputs for every function."""
    rng = np.random.default_rng(seed)
    out = {"seed": seed, "functions": {}}
    for fn in functions:
        rows = []
        for _ in range(n):
            x = [float(rng.uniform(*_RANGES[p.name])) for p in fn.inputs]
            rows.append({"in": x, "out": fn.python(x)})
        out["functions"][fn.name] = rows
    return out


def manifest(functions: Sequence[ExportedFunction], model, design, lang: str,
             files: Sequence[str]) -> dict:
    """The manifest: functions with inputs, outputs and constants; model, design, generator."""
    return {
        "generator": {"name": "eha_design", "version": __version__, "sympy": sp.__version__,
                      "casadi": ca.__version__},
        "language": lang,
        "files": list(files),
        "model": {"name": model.name, "source": model.source,
                  "reduced_form": {s.name: {"value": float(v), "unit": u} for s, v, u in
                                   zip(L.MODEL_COEFFS, L.controller_coefficients(model, design),
                                       L.MODEL_COEFF_UNITS, strict=True)}},
        "design": design.to_dict(),
        "sample_time_s": design.sample_time,
        "discretisation": "exact zero-order hold: inputs (u, y, zh4) held over one sample Ts; "
                          "discrete matrices from scipy.linalg.expm of the augmented matrix "
                          "[[A, B], [0, 0]] Ts",
        "calling_convention": {
            "c": "int NAME(const double *in, double *out); returns 0 ok, 1 non-finite input "
                 "(out untouched), 2 non-finite output",
            "python": "NAME(inputs: list) -> list; raises ValueError on non-finite values"},
        "functions": [
            {"name": fn.name, "description": fn.description,
             "inputs": [{"index": k, "name": p.name, "unit": p.unit, "meaning": p.meaning}
                        for k, p in enumerate(fn.inputs)],
             "outputs": [{"index": k, "name": p.name, "unit": p.unit, "meaning": p.meaning}
                         for k, p in enumerate(fn.outputs)],
             "constants": [{"name": c.c_name, "value": c.value, "unit": c.unit,
                            "meaning": c.meaning} for c in fn.constants.values()]}
            for fn in functions],
    }


#: Names of the files an export writes (any basename): only these are ever replaced or removed.
_EXPORT_FILE = re.compile(r"[A-Za-z][A-Za-z0-9_]*\.(c|h|py)|test_vectors\.json|manifest\.json")


def previous_export(out_dir) -> list[str]:
    """The files a previous export listed in ``out_dir/manifest.json`` (an eha_design
    manifest), restricted to names an export writes (the manifest is not trusted with paths)."""
    man = Path(out_dir) / "manifest.json"
    try:
        data = json.loads(man.read_text(encoding="utf-8"))
        if data.get("generator", {}).get("name") != "eha_design":
            return []
        files = [f for f in data.get("files", []) if isinstance(f, str)]
    except (OSError, ValueError, AttributeError):
        return []
    return [f for f in files if _EXPORT_FILE.fullmatch(f)]


def export_plan(out_dir, lang: str, basename: str = BASENAME, force: bool = False
                ) -> tuple[list[str], list[str]]:
    """``(files to write, stale files to remove)`` for an export into ``out_dir``.

    A folder is the export's own when it is missing, empty, or holds only files a previous
    export listed in its manifest.json (and Python's ``__pycache__`` of the exported module).
    The stale files are those the previous export listed and this one does not write (e.g.
    the ``.c``/``.h`` when Python is exported into the same folder), so that manifest.json
    stays true: it lists exactly the files of the last export.

    Raises
    ------
    ParameterError
        If ``out_dir`` is a file, or holds other files and ``force`` is false.
    """
    basename = identifier(basename, "export basename")
    out_dir = Path(out_dir)
    names = ([f"{basename}.c", f"{basename}.h"] if lang == "c" else [f"{basename}.py"]) + \
        ["test_vectors.json", "manifest.json"]
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError(f"export folder {str(out_dir)!r} exists and is not a folder")
    if not out_dir.is_dir():
        return names, []
    before = previous_export(out_dir)
    ours = set(before) | set(names) | {"__pycache__"}
    foreign = sorted(q.name for q in out_dir.iterdir() if q.name not in ours)
    if foreign and not force:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        raise ParameterError(
            f"export folder {str(out_dir)!r} holds files no earlier export wrote "
            f"({', '.join(repr(f) for f in foreign[:3])}{more}); choose an empty or new "
            "folder, or pass force=True (--force) to write beside them (same-named files are "
            "replaced)")
    stale = [f for f in before if f not in names and (out_dir / f).is_file()]
    return names, stale


def export(model, design, lang: str, out_dir, basename: str = BASENAME, n_vectors: int = 20,
           force: bool = False) -> dict[str, Path]:
    """Write the export for ``model`` and ``design`` into ``out_dir`` (created if missing).

    Parameters
    ----------
    lang : {"c", "python"}
        ``c``: ``<basename>.c`` and ``.h``; ``python``: ``<basename>.py``. Both also write
        ``manifest.json`` and ``test_vectors.json``.
    basename : str
        Stem of the source files and the header guard: ``[A-Za-z][A-Za-z0-9_]*``, at most 31
        characters, not a C keyword.
    force : bool
        Write into a folder that holds files no earlier export wrote (see
        :func:`export_plan`; same-named files are replaced).

    Returns
    -------
    dict
        File role -> path. Files of a previous export into the folder that this one does not
        write are removed (the manifest lists exactly the files of this export).

    Raises
    ------
    DesignError
        On an unknown ``lang``.
    ParameterError
        On a bad ``basename``, or a foreign non-empty folder without ``force``.
    """
    if lang not in LANGS:
        raise DesignError(f"export language must be one of {LANGS}; received {lang!r}")
    basename = identifier(basename, "export basename")
    _, stale = export_plan(out_dir, lang, basename, force)
    out_dir = Path(out_dir)
    fns = build_functions(model, design)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    if lang == "c":
        c_text, h_text = c_source(fns, model, design, basename)
        paths["c"] = out_dir / f"{basename}.c"
        paths["h"] = out_dir / f"{basename}.h"
        paths["c"].write_text(c_text)
        paths["h"].write_text(h_text)
    else:
        paths["python"] = out_dir / f"{basename}.py"
        paths["python"].write_text(python_source(fns, model, design))
    paths["test_vectors"] = out_dir / "test_vectors.json"
    paths["test_vectors"].write_text(json.dumps(make_test_vectors(fns, n_vectors), indent=1))
    files = [p.name for p in paths.values()] + ["manifest.json"]
    paths["manifest"] = out_dir / "manifest.json"
    paths["manifest"].write_text(json.dumps(manifest(fns, model, design, lang, files), indent=1))
    for name in stale:
        (out_dir / name).unlink(missing_ok=True)
    return paths
