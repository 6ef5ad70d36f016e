"""The bridge from SymPy, the single source of truth, to CasADi and to NumPy callables.

Every numeric function in eha_design (plant right-hand side, control laws, observer) is
generated here from a SymPy expression; nothing is typed a second time. :func:`to_casadi`
walks the SymPy tree once (shared sub-expressions are translated once) and returns CasADi
expressions; :func:`casadi_function` wraps them into a ``casadi.Function`` with named inputs.

Examples
--------
>>> import sympy as sp
>>> x, y = sp.symbols("x y")
>>> f = casadi_function("f", [("x", [x]), ("y", [y])], [("out", [x**2 * sp.sin(y)])])
>>> float(f(3.0, 0.0))
0.0
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import casadi as ca
import sympy as sp

from ..errors import EhaDesignError

__all__ = [
    "casadi_function",
    "to_casadi",
]

_UNARY = {
    sp.sin: ca.sin,
    sp.cos: ca.cos,
    sp.tan: ca.tan,
    sp.tanh: ca.tanh,
    sp.exp: ca.exp,
    sp.log: ca.log,
    sp.atan: ca.atan,
    sp.Abs: ca.fabs,
    sp.sign: ca.sign,
    sp.sqrt: ca.sqrt,
}


def to_casadi(
    exprs: Iterable[sp.Expr], symbols: Mapping[sp.Symbol, ca.SX | ca.MX]
) -> list[ca.SX | ca.MX]:
    """Translate SymPy expressions to CasADi, with ``symbols`` giving each free symbol's value.

    Supports sums, products, powers, rational and float constants, the usual elementary
    functions, ``Abs``, ``sign``, ``Min``, ``Max`` and ``Piecewise`` (as nested ``if_else``).

    Raises
    ------
    EhaDesignError
        If an expression has a free symbol not in ``symbols`` or a function not supported.
    """
    cache: dict[sp.Basic, object] = {}

    def walk(e: sp.Basic):
        if e in cache:
            return cache[e]
        if isinstance(e, sp.Symbol):
            if e not in symbols:
                raise EhaDesignError(f"symbol {e} has no CasADi value (known: {list(symbols)})")
            out = symbols[e]
        elif e.is_Number or e in (sp.pi, sp.E):
            out = float(e)
        elif isinstance(e, sp.Add):
            args = [walk(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = out + a
        elif isinstance(e, sp.Mul):
            args = [walk(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = out * a
        elif isinstance(e, sp.Pow):
            base, expo = e.args
            b = walk(base)
            if expo == -1:
                out = 1.0 / b
            elif expo.is_Integer and 0 < int(expo) <= 4:
                out = b
                for _ in range(int(expo) - 1):
                    out = out * b
            elif expo == sp.Rational(1, 2):
                out = ca.sqrt(b)
            else:
                out = b ** walk(expo)
        elif isinstance(e, sp.Max | sp.Min):
            op = ca.fmax if isinstance(e, sp.Max) else ca.fmin
            args = [walk(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = op(out, a)
        elif isinstance(e, sp.Piecewise):
            out = None
            for value, cond in reversed(e.args):
                v = walk(value)
                out = v if (cond is sp.true or out is None) else ca.if_else(walk(cond), v, out)
        elif isinstance(e, sp.StrictLessThan | sp.LessThan):
            out = walk(e.lhs) < walk(e.rhs) if e.rel_op == "<" else walk(e.lhs) <= walk(e.rhs)
        elif isinstance(e, sp.StrictGreaterThan | sp.GreaterThan):
            out = walk(e.lhs) > walk(e.rhs) if e.rel_op == ">" else walk(e.lhs) >= walk(e.rhs)
        elif e.func in _UNARY:
            out = _UNARY[e.func](walk(e.args[0]))
        else:
            raise EhaDesignError(f"cannot translate {e.func.__name__} to CasADi: {e}")
        cache[e] = out
        return out

    return [walk(sp.sympify(e)) for e in exprs]


def casadi_function(
    name: str,
    inputs: Sequence[tuple[str, Sequence[sp.Symbol]]],
    outputs: Sequence[tuple[str, Sequence[sp.Expr]]],
    sx: bool = True,
) -> ca.Function:
    """A ``casadi.Function`` computing ``outputs`` from named vector ``inputs``.

    Parameters
    ----------
    name : str
        Function name (also the C symbol if the function is code-generated).
    inputs : sequence of (name, symbols)
        Each input is a column vector whose entries are the given SymPy symbols.
    outputs : sequence of (name, expressions)
        Each output is a column vector of the given SymPy expressions.
    sx : bool
        Build on ``casadi.SX`` (default; fastest for scalar-heavy expressions) or ``MX``.
    """
    kind = ca.SX if sx else ca.MX
    values: dict[sp.Symbol, object] = {}
    ca_inputs = []
    for in_name, syms in inputs:
        v = kind.sym(in_name, len(syms))
        ca_inputs.append(v)
        for k, s in enumerate(syms):
            values[s] = v[k]
    ca_outputs = [ca.vertcat(*to_casadi(exprs, values)) for _, exprs in outputs]
    return ca.Function(
        name, ca_inputs, ca_outputs, [n for n, _ in inputs], [n for n, _ in outputs]
    )
