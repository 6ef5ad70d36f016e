"""Export of the cascade law's controller step (DV-SMC and SMC): CasADi-generated C99 and Python.

The cascade law (:mod:`eha_design.controller.cascade_law`) is one ``casadi.Function``
(:func:`~eha_design.controller.cascade_law.controller_function`, generated from the SymPy law):
Kalman update, least-squares sliding-mode command and the drive limits, one controller sample.
Its numbers for a model and a design (the data vector of
:func:`eha_design.controller.cascade_design.cascade_data`, the surface gains, the move
weight, the limits, the drive-loop gains) are inputs of that function. The export keeps it so:

- **C99**: CasADi's own code generator writes that same function (named ``eha_dvsmc_core`` /
  ``eha_smc_core``, internal helpers ``static``, no memory objects, work vector passed in);
  the numbers are ``static const double`` arrays; the wrapper
  ``int eha_dvsmc_cascade_step(const double *in, double *out)`` (``eha_smc_cascade_step``)
  follows the project's convention (0 ok, 1 non-finite input with ``out`` untouched, 2
  non-finite output with ``out`` untouched). The work arrays are ``static`` and sized from
  ``f.sz_w()``, ``f.sz_iw()``, ``f.sz_arg()``, ``f.sz_res()``: no dynamic allocation, and the
  step is not reentrant (one call at a time per function, as a controller sample is).
- **Python**: the same CasADi function with the numbers bound (:attr:`CascadeExport.python`,
  :attr:`CascadeExport.casadi`); the exported module embeds the function serialized by CasADi
  and the numbers as lists, and needs ``casadi`` to run.

``in`` = [xd, xd1, xd2, xd3, y_position, omega, i, x_prev[12], u_prev] (20),
``out`` = [u, sigma, x_hat[12]] (14); units in the manifest (:func:`cascade_ports`).

Examples
--------
>>> from eha_design.params import load_model
>>> from eha_design.tuning.defaults import default_design
>>> model = load_model("wang2021")
>>> [f.name for f in cascade_functions(model, default_design(model))]  # doctest: +SKIP
['eha_dvsmc_cascade_step', 'eha_smc_cascade_step']
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..controller import laws as L
from ..controller.cascade_law import (
    KALMAN_LABELS,
    KALMAN_UNITS,
    MEASUREMENTS,
    NK,
    controller_function,
    data_layout,
)

__all__ = ["CascadeExport", "cascade_functions", "cascade_ports", "cascade_c_source",
           "cascade_python_source", "random_inputs"]

KINDS = ("dvsmc", "smc")
N_IN = 4 + len(MEASUREMENTS) + NK + 1
N_OUT = 2 + NK
#: The C name of the CodeGenerator (prefix of CasADi's internal symbols) and of the cores.
_GEN_NAME = "eha_cas"
_MEAS = (("y_position", "m", "measured piston position (through the feedback filter when the "
                             "design has one, as the controller's model assumes)"),
         ("omega", "rad/s", "measured motor speed"),
         ("i", "A", "measured motor current"))
_KALMAN_MEANINGS = {
    "x": "piston position", "v": "piston velocity", "dp": "load pressure p1 - p2",
    "omega": "motor speed", "i": "motor current", "speed_integral": "speed-loop integral term",
    "current_integral": "current-loop integral term", "filter_y": "feedback filter output",
    "filter_dy": "feedback filter output rate",
    "force": "disturbance: force opposing extension (load + constant friction)",
    "flow": "disturbance: unmodelled flow of the pressure equation",
    "command_offset": "disturbance: offset of the speed command the drive receives",
    "previous_command": "the command sent at the sample before (known, not estimated: the "
                        "drive receives it over the computation delay)"}


@dataclass(frozen=True)
class Port:
    """One entry of an input or output vector (exported functions' ports, SymPy and CasADi)."""

    name: str
    unit: str
    meaning: str


@dataclass(frozen=True)
class ArrayConstant:
    """An array of numbers baked into the exported code (``value``: the numbers)."""

    c_name: str
    value: tuple
    unit: str
    meaning: str


@dataclass(frozen=True)
class CascadeExport:
    """One exported cascade controller step (see the module docstring)."""

    name: str
    kind: str
    description: str
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    #: C name -> ArrayConstant, in the order of the core function's inputs 4.. (data, gains,
    #: move_weight, limits, kp_speed, voltage_limit, kp_current).
    constants: dict
    #: ``controller_function`` renamed for C (inputs ref, y, x_prev, u_prev, then the numbers).
    core: ca.Function
    #: The core with the constants bound: ``in[19] -> out[13]``.
    casadi: ca.Function
    #: ``python(in) -> list[float]``; ValueError on a non-finite input or output.
    python: Callable
    #: Typical input magnitudes for the random test vectors: (rest input, scale) [SI].
    rest: np.ndarray = field(repr=False, default=None)
    scale: np.ndarray = field(repr=False, default=None)
    #: Extra manifest entries (data-vector layout).
    extra: dict = field(default_factory=dict)

    def evaluate(self, inputs: Sequence[float]) -> list[float]:
        """The Python callable on one input vector."""
        return self.python(inputs)


def cascade_ports() -> tuple[tuple[Port, ...], tuple[Port, ...]]:
    """``(inputs, outputs)`` of the exported step, with units [SI] and meanings."""
    ref = [Port(n, u, m) for n, u, m in zip(L.LAW_INPUT_NAMES[:4], L.LAW_INPUT_UNITS[:4],
                                             L.LAW_INPUT_MEANINGS[:4], strict=True)]
    meas = [Port(*p) for p in _MEAS]
    xp = [Port(f"x_prev_{n}", u, f"Kalman estimate at the previous sample: {_KALMAN_MEANINGS[n]}")
          for n, u in zip(KALMAN_LABELS, KALMAN_UNITS, strict=True)]
    ins = (*ref, *meas, *xp, Port("u_prev", "rad/s", "motor-speed command applied over the "
                                  "last sample (the previous output u)"))
    outs = (Port("u", "rad/s", "motor-speed command u* to hold over the next sample (within "
                 "the speed limit and the current-limit bounds of the law)"),
            Port("sigma", "m/s^2", "sliding surface at this sample (from the Kalman estimate)"),
            *(Port(f"x_hat_{n}", u, f"Kalman estimate at this sample: {_KALMAN_MEANINGS[n]} "
                   "(pass back as x_prev)")
              for n, u in zip(KALMAN_LABELS, KALMAN_UNITS, strict=True)))
    return ins, outs


def _limits(model, design) -> tuple[float, float]:
    """(speed limit [rad/s], current limit [A]) as the simulation applies them to the cascade
    law (:func:`eha_design.controller.design.law_speed_limit`: without an explicit speed limit)."""
    from ..controller.design import law_speed_limit

    return float(law_speed_limit(model, design, "dvsmc")), model.motor.current_limit


def cascade_functions(model, design) -> list[CascadeExport]:
    """The cascade controller steps (DV-SMC, SMC) of ``design`` on ``model``; ``[]`` unless
    ``design.law == "cascade"``.

    The numbers are those :func:`eha_design.simulate` uses for the same design: the data
    vector of :func:`eha_design.controller.cascade_design.cascade_data` (with the design's
    filter), the gains of :func:`eha_design.laws.gain_vector`, ``design.cascade.move_weight``,
    the speed limit ``U_bus / Ke`` and the current limit, ``design.speed_loop.kp``, the voltage
    limit ``U_bus`` and ``design.current_loop.kp``.

    Raises
    ------
    RuntimeError
        If :func:`~eha_design.controller.cascade_law.controller_function` has an input this
        export has no number for (its signature changed).
    """
    if design.law != "cascade":
        return []
    from ..controller.cascade_design import cascade_data

    filtered = design.feedback_filter_hz > 0
    horizon = design.cascade.horizon
    data = np.asarray(cascade_data(model, design, filtered=filtered), dtype=float)
    lim = _limits(model, design)
    ins, outs = cascade_ports()
    layout = {k: {"offset": off, "shape": list(shape)}
              for k, (off, shape) in data_layout(horizon).items()}
    numbers = {
        "data": ("EHA_CASCADE_DATA", data, "mixed (see layout)",
                 "controller data vector (cascade_law.data_layout, matrices column-major): ZOH "
                 "model [Phi, gamma0], Gamma, Kalman gain M, prediction matrices P_j, H_j"),
        "move_weight": ("EHA_CASCADE_MOVE_WEIGHT", [design.cascade.move_weight], "-",
                        "move-suppression weight lambda (dimensionless)"),
        "limits": ("EHA_CASCADE_LIMITS", lim, "rad/s, A",
                   "speed limit U_bus/Ke [rad/s], current limit [A]"),
        "kp_speed": ("EHA_CASCADE_KP_SPEED", [design.speed_loop.kp], "A/(rad/s)",
                     "speed-loop proportional gain (the law bounds i_ref = kp (u - omega) + I_w)"),
        "voltage_limit": ("EHA_CASCADE_VOLTAGE_LIMIT", [model.motor.bus_voltage], "V",
                          "current-loop voltage limit: the bus voltage"),
        "kp_current": ("EHA_CASCADE_KP_CURRENT", [design.current_loop.kp], "V/A",
                       "current-loop proportional gain (the law bounds U = kp (i_ref - i) + I_i)"),
    }
    rest, scale = _input_scales(model, design)
    out = []
    for kind in KINDS:
        block = getattr(design, kind)
        f = controller_function(kind, block.reaching, horizon, float(design.sample_time),
                                filtered)
        core_name = f"eha_{kind}_core"
        sx = f.sx_in()
        core = ca.Function(core_name, sx, f.call(sx), f.name_in(), f.name_out())
        own = {**numbers, "gains": (
            f"EHA_{kind.upper()}_CASCADE_GAINS", L.gain_vector(design, kind),
            ", ".join(f"{s.name} [{L.GAIN_UNITS[s.name]}]" for s in L.GAINS[kind]),
            f"{kind} surface and reaching-law gains ({', '.join(s.name for s in L.GAINS[kind])})")}
        unknown = [n for n in core.name_in()[4:] if n not in own]
        if unknown or core.name_in()[:4] != ["ref", "y", "x_prev", "u_prev"]:
            raise RuntimeError(f"cascade export: controller_function inputs {core.name_in()} "
                               f"changed; no number for {unknown}")
        # the constants in the order of the core's inputs 4.. (the wrapper passes them so)
        consts = {}
        for n in core.name_in()[4:]:
            cname, vals, unit, meaning = own[n]
            consts[cname] = ArrayConstant(cname, tuple(float(v) for v in np.ravel(vals)), unit,
                                          meaning)
            if len(consts[cname].value) != core.numel_in(n):
                raise RuntimeError(f"cascade export: input {n} has {core.numel_in(n)} entries; "
                                   f"{len(consts[cname].value)} numbers")
        bound = _bind(core, consts, f"eha_{kind}_cascade_step")
        label = "DV-SMC" if kind == "dvsmc" else "SMC"
        desc = (f"{label} cascade law, one controller sample (Ts = {design.sample_time:g} s): "
                f"Kalman update, least-squares sliding-mode command over {horizon} samples "
                f"(reaching law '{block.reaching}'), speed and current limits inside the law; "
                f"C generated by CasADi {ca.__version__} from cascade_law.controller_function")
        out.append(CascadeExport(f"eha_{kind}_cascade_step", kind, desc, ins, outs, consts, core,
                                 bound, _python_callable(bound, f"eha_{kind}_cascade_step"),
                                 rest, scale, {"data_layout": layout,
                                               "filtered_position": filtered}))
    return out


def _bind(core: ca.Function, consts: dict, name: str) -> ca.Function:
    """``core`` with its inputs 4.. bound to the constants: ``in[19] -> out[13]``."""
    x = ca.SX.sym("in", N_IN)
    args = [x[0:4], x[4:7], x[7:7 + NK], x[7 + NK]]
    args += [ca.DM(list(c.value)) for c in consts.values()]
    u, s, xh = core(*args)
    return ca.Function(name, [x], [ca.vertcat(u, s, xh)], ["in"], ["out"])


def _python_callable(bound: ca.Function, name: str) -> Callable:
    def python(inp):
        v = [float(x) for x in inp]
        if len(v) != N_IN:
            raise ValueError(f"{name}: expected {N_IN} inputs; received {len(v)}")
        if not all(math.isfinite(x) for x in v):
            raise ValueError(f"{name}: inputs must be finite; received {v!r}")
        out = [float(x) for x in np.asarray(bound(v), dtype=float).ravel()]
        if not all(math.isfinite(x) for x in out):  # the C returns 2 here
            raise ValueError(f"{name}: output is not finite for inputs {v!r}: {out!r}")
        return out

    return python


def _input_scales(model, design) -> tuple[np.ndarray, np.ndarray]:
    """(rest input, scale) [SI] of the 19 inputs: at rest holding the model's load; scales from
    the stroke, the rated speed, the design bandwidth and the Kalman state scales."""
    from ..controller.cascade_design import _scales
    from ..model.plant import equilibrium

    # the Kalman estimate at rest holding the load, as simulate() starts it
    # (eha_design.sim.run.initial_state; not imported: codegen must not import sim)
    ff = model.load.static_friction
    op = equilibrium(model, 0.0, None, ff)
    kf = np.zeros(NK)
    kf[:5] = op.x
    kf[KALMAN_LABELS.index("speed_integral")] = op.x[4]
    kf[KALMAN_LABELS.index("current_integral")] = op.U
    kf[KALMAN_LABELS.index("filter_y")] = op.x[0]
    kf[KALMAN_LABELS.index("force")] = model.load.force + ff
    kf[KALMAN_LABELS.index("previous_command")] = op.x[3]
    stroke, speed = model.cylinder.stroke, model.ratings.speed
    wn = design.dvsmc.omega_n
    w_lim, i_lim = _limits(model, design)
    pos = kf[KALMAN_LABELS.index("filter_y" if design.feedback_filter_hz > 0 else "x")]
    rest = np.array([kf[0], 0, 0, 0, pos, kf[3], kf[4], *kf, kf[3]])
    scale = np.array([stroke / 2, speed, speed * wn, speed * wn ** 2, stroke / 2, w_lim, i_lim,
                      *_scales(model), w_lim, w_lim])
    return rest, scale


def random_inputs(fn: CascadeExport, rng: np.random.Generator, n: int) -> list[list[float]]:
    """``n`` seeded inputs: the rest state perturbed by ``a * scale * U(-1, 1)``, with
    ``a = 10**U(-4, 0)`` per vector, so that both the linear region (small ``a``) and the
    limits (large ``a``) are exercised."""
    rows = []
    for _ in range(n):
        a = 10.0 ** rng.uniform(-4.0, 0.0)
        rows.append([float(v) for v in fn.rest + a * fn.scale * rng.uniform(-1, 1, N_IN)])
    return rows


# --------------------------------------------------------------------------- C


def _c_array(c: ArrayConstant) -> str:
    vals = ", ".join(repr(float(v)) for v in c.value)
    return (f"/* [{c.unit}] {c.meaning} */\n"
            f"static const double {c.c_name}[{len(c.value)}] = {{{vals}}};")


_FUNC_START = re.compile(r"^(?:static\s+)?[A-Za-z_][\w\s\*]*?\b(\w+)\(([^)]*)\)\s*\{\s*$")


def _void_unused_parameters(code: str) -> str:
    """CasADi's fixed calling convention leaves parameters unused (``iw``, ``mem``, ...), which
    ``-Wextra -Werror`` rejects: add ``(void)name;`` for each one a function body never uses.
    Function bodies in CasADi's output start at column 0 and end at a ``}`` at column 0."""
    lines = code.split("\n")
    out, k = [], 0
    while k < len(lines):
        m = _FUNC_START.match(lines[k])
        if not m:
            out.append(lines[k])
            k += 1
            continue
        end = k + 1
        while end < len(lines) and lines[end] != "}":
            end += 1
        body = "\n".join(lines[k + 1:end])
        names = []
        for p in m.group(2).split(","):
            p = p.strip()
            if p and p != "void":
                names.append(re.findall(r"\w+", p)[-1])
        unused = [n for n in names if not re.search(rf"\b{n}\b", body)]
        out.append(lines[k])
        if unused:
            out.append("  " + " ".join(f"(void){n};" for n in unused))
        out.extend(lines[k + 1:end + 1])
        k = end + 1
    return "\n".join(out)


def casadi_c_code(functions: Sequence[CascadeExport]) -> str:
    """CasADi's C for the cores of ``functions`` (one generator: helpers shared and static;
    ``<math.h>`` is included once by the file it goes into)."""
    opts = {"with_header": False, "with_mem": False, "main": False, "mex": False,
            "with_export": False, "casadi_real": "double", "casadi_int": "int",
            "include_math": False, "static_aux": True, "avoid_stack": True, "verbose": False}
    gen = ca.CodeGenerator(_GEN_NAME, opts)
    for fn in functions:
        gen.add(fn.core)
    return _void_unused_parameters(gen.dump())


def _c_wrapper(fn: CascadeExport) -> str:
    core = fn.core
    args = ["in", "in + 4", f"in + {4 + len(MEASUREMENTS)}", f"in + {N_IN - 1}",
            *fn.constants]
    p = fn.name.upper()
    lines = [
        f"#define {p}_SZ_ARG {max(core.sz_arg(), core.n_in())}",
        f"#define {p}_SZ_RES {max(core.sz_res(), core.n_out())}",
        f"#define {p}_SZ_IW {max(core.sz_iw(), 1)}",
        f"#define {p}_SZ_W {max(core.sz_w(), 1)}",
        f"int {fn.name}(const double *in, double *out)",
        "{",
        "    /* CasADi work vectors, sized from sz_arg/res/iw/w: static, not reentrant */",
        f"    static const casadi_real *arg[{p}_SZ_ARG];",
        f"    static casadi_real *res[{p}_SZ_RES];",
        f"    static casadi_int iw[{p}_SZ_IW];",
        f"    static casadi_real w[{p}_SZ_W];",
        f"    double r[{N_OUT}];",
        "    int k;",
        f"    for (k = 0; k < {N_IN}; ++k) {{",
        "        if (!isfinite(in[k])) return 1;",
        "    }",
        *(f"    arg[{k}] = {a};" for k, a in enumerate(args)),
        "    res[0] = r;",
        "    res[1] = r + 1;",
        "    res[2] = r + 2;",
        f"    if ({core.name()}(arg, res, iw, w, 0) != 0) return 2;",
        f"    for (k = 0; k < {N_OUT}; ++k) {{",
        "        if (!isfinite(r[k])) return 2;",
        "    }",
        f"    for (k = 0; k < {N_OUT}; ++k) out[k] = r[k];",
        "    return 0;",
        "}",
    ]
    return "\n".join(lines)


def cascade_c_source(functions: Sequence[CascadeExport], doc: Callable) -> str:
    """The C of the cascade steps: constants, CasADi's code, the wrappers (``doc(fn)``: the
    wrapper's comment, as for the other exported functions)."""
    if not functions:
        return ""
    consts: dict[str, ArrayConstant] = {}
    for fn in functions:
        consts.update(fn.constants)
    parts = ["/* ---- cascade law: numbers of the model and design ---- */"]
    parts += [_c_array(c) for c in consts.values()]
    parts += ["", "/* ---- cascade law: generated by CasADi "
              f"{ca.__version__} (CodeGenerator, no memory objects) ---- */",
              casadi_c_code(functions), "/* ---- cascade law: the exported steps ---- */"]
    for fn in functions:
        parts += [doc(fn), _c_wrapper(fn), ""]
    return "\n".join(parts)


# --------------------------------------------------------------------------- Python


def cascade_python_source(functions: Sequence[CascadeExport]) -> str:
    """Python for the cascade steps: the numbers as lists, the cores serialized by CasADi."""
    if not functions:
        return ""
    consts: dict[str, ArrayConstant] = {}
    for fn in functions:
        consts.update(fn.constants)
    out = ["", "", "# ---- cascade law: the CasADi function (serialized) with the numbers bound; "
           "needs casadi", ""]
    out += [f"{c.c_name} = {[float(v) for v in c.value]!r}  # [{c.unit}] {c.meaning}"
            for c in consts.values()]
    out.append("_CASCADE_CORES = {")
    out += [f"    {fn.core.name()!r}: {fn.core.serialize()!r}," for fn in functions]
    out += ["}", "_CASCADE_LOADED = {}", "", "",
            "def _cascade_core(name):",
            "    if name not in _CASCADE_LOADED:",
            "        import casadi",
            "        _CASCADE_LOADED[name] = casadi.Function.deserialize(_CASCADE_CORES[name])",
            "    return _CASCADE_LOADED[name]"]
    for fn in functions:
        out += ["", "",
                f"def {fn.name}(inp):",
                f'    """{fn.description}.', "",
                "    Inputs: " + ", ".join(f"{p.name} [{p.unit}]" for p in fn.inputs) + ".",
                "    Outputs: " + ", ".join(f"{p.name} [{p.unit}]" for p in fn.outputs) + ".",
                '    """',
                f"    if len(inp) != {N_IN}:",
                f"        raise ValueError('{fn.name}: expected {N_IN} inputs')",
                "    v = [float(x) for x in inp]",
                "    if not all(math.isfinite(x) for x in v):",
                f"        raise ValueError('{fn.name}: inputs must be finite')",
                f"    u, s, xh = _cascade_core({fn.core.name()!r})(v[0:4], v[4:7], v[7:{7 + NK}], "
                f"v[{N_IN - 1}], {', '.join(fn.constants)})",
                "    out = [float(u), float(s)] + [float(x) for x in xh.full().ravel()]",
                "    if not all(math.isfinite(x) for x in out):",
                f"        raise ValueError('{fn.name}: output is not finite')",
                "    return out"]
    return "\n".join(out) + "\n"
