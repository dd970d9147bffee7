"""The fixed-step Runge-Kutta schemes, defined once as tables.

Every stepper derives its arithmetic from :data:`SCHEMES`: the Python master's step
(:meth:`simwire.master.Model.step_function`), the collapsed linear step's matrices
(:func:`linear_step`, used by :meth:`simwire.fusion.FusedLinear.transition`) and the C of
the native engine and of exported FMUs (:func:`c_statements`).  A scheme is its stages and
its final combination, written with the step's named factors (``h``, ``half = 0.5 * h``,
``sixth = h / 6.0``) so that every printer computes the same floating-point operations
in the same order::

    k1 = f(t, x)
    x_j = x + a_j * k_{j-1},    k_j = f(t + c_j, x_j)        (stages j = 2 ..)
    x+ = x + b * combine(k1, k2, ...)

``combine`` is a small expression tree: an int ``j`` is ``k_j``; ``("+", p, q)`` and
``("*", number, p)`` are sums and scalings, evaluated left to right as written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Scheme:
    """One explicit Runge-Kutta scheme.

    Attributes
    ----------
    stages : tuple of (str, str)
        Per stage after the first: ``(c, a)``, the factor names of its time offset
        ``t + c`` and of its state ``x + a * k_previous``.
    weight : str
        The factor name ``b`` of the final combination.
    combine : int or tuple
        The expression tree of the final combination.
    """

    stages: tuple
    weight: str
    combine: object


SCHEMES = {
    "euler": Scheme((), "h", 1),
    "heun": Scheme((("h", "h"),), "half", ("+", 1, 2)),
    "rk4": Scheme((("half", "half"), ("half", "half"), ("h", "h")), "sixth",
                  ("+", ("+", 1, ("*", 2.0, ("+", 2, 3))), 4)),
}


def partial_scheme(solver: str) -> Scheme:
    """The scheme of a partial step (an FMU's communication point off the grid) of
    ``solver``: its own stages; ``expm`` has none and steps RK4's (within RK4's local
    error of the exact step), in both exported back ends alike."""
    return SCHEMES.get(solver, SCHEMES["rk4"])


def factors(h: float) -> dict:
    """The named factors of a step ``h``, computed as every printer computes them."""
    return {"h": h, "half": 0.5 * h, "sixth": h / 6.0}


def evaluate(tree, ks):
    """The combination ``tree`` of the stage values ``ks`` (``ks[0]`` is ``k1``), with
    numpy's ``+`` and ``*`` in the tree's order."""
    if isinstance(tree, int):
        return ks[tree - 1]
    op, p, q = tree
    if op == "+":
        return evaluate(p, ks) + evaluate(q, ks)
    return p * evaluate(q, ks)


def c_expression(tree, k_name) -> str:
    """C of ``tree`` with ``k_name(j)`` the C of ``k_j`` (element ``i``)."""
    if isinstance(tree, int):
        return k_name(tree)
    op, p, q = tree
    if op == "+":
        return f"({c_expression(p, k_name)} + {c_expression(q, k_name)})"
    return f"{float(p)!r} * {c_expression(q, k_name)}"


def linear_step(scheme: Scheme, A, Bs, h: float):
    """``(Phi, [(c, [G for each input]), ...])`` of one step of ``x' = A x + sum B_i w_i``.

    The scheme applied to a linear system is linear in ``x`` and in the inputs at the stage
    times: each ``k_j = P_j x + sum_c Q_jc w(t + c h)``, composed stage by stage and combined
    with the final tree.  ``A`` and ``B_i`` may carry a leading batch axis.  ``c`` is the
    time offset as a fraction of ``h`` (0, 0.5, 1).
    """
    f = factors(h)
    eye = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    offsets = [0.0] + [f[c] / h for c, _a in scheme.stages]
    # k_j as (P_j, {c: [Q_jci per input]})
    ks = [(A, {0.0: list(Bs)})]
    for (c, a), offset in zip(scheme.stages, offsets[1:]):
        P_prev, Q_prev = ks[-1]
        P = A @ (eye + f[a] * P_prev)
        Q = {key: [A @ (f[a] * q) for q in qs] for key, qs in Q_prev.items()}
        Q[offset] = [q + b for q, b in zip(Q[offset], Bs)] if offset in Q else list(Bs)
        ks.append((P, Q))
    b = f[scheme.weight]
    phi = eye + b * evaluate(scheme.combine, [P for P, _Q in ks])
    terms = []
    for offset in sorted({key for _P, Q in ks for key in Q}):
        zero = [np.zeros_like(B) for B in Bs]
        per_k = [Q.get(offset, zero) for _P, Q in ks]
        terms.append((offset, [b * evaluate(scheme.combine, [qs[i] for qs in per_k])
                               for i in range(len(Bs))]))
    return phi, terms


def c_statements(scheme: Scheme, stage, k_names=("k1v", "k2v", "k3v", "k4v")) -> list[str]:
    """The C of one step of the states ``x`` (``NX`` of them) after ``k1`` is computed.

    The C sees ``h``, ``half`` and ``sixth`` (:func:`factors`) and ``t``; ``xs`` holds a
    stage's state.

    Parameters
    ----------
    stage : callable
        ``stage(state, time, k) -> list of str``: the statements evaluating the blocks
        between steps at ``(time, state)`` and the derivatives into ``k``.
    """
    loop = "      for (long i = 0; i < NX; ++i) "
    lines = []
    if any(c == "half" for c, _a in scheme.stages):
        lines.append("      const double th = t + half;")
    for j, (c, a) in enumerate(scheme.stages, start=2):
        lines.append(loop + f"xs[i] = x[i] + {a} * {k_names[j - 2]}[i];")
        lines += stage("xs", "th" if c == "half" else "t + h", k_names[j - 1])
    final = c_expression(scheme.combine, lambda j: f"{k_names[j - 1]}[i]")
    lines.append(loop + f"x[i] = x[i] + {scheme.weight} * {final};")
    return lines
