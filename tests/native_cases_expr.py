"""Contract cases of the expression blocks (blocks/expression.py): math.expr and
continuous.expr, each with its user parameters swept over 3 members (their expressions
use comparisons, and/or/not, where and if-else too: Coulomb friction in the ODE)."""

from __future__ import annotations

from contract_cases import case, header, math_case

# vectors x (a sine) and v (a ramp), both 3 wide; a user scalar and a user vector
FCN = ('{type: math.expr, inputs: [x, v], params: {k: 2.0, g: [0.5, -1.0, 2.0]}, '
       'outputs: {y: "k*sin(x) + v**2/(1 + abs(x)) - exp(-t)", '
       'z: "[tanh(g*v), atan2(x[0], 2 + v[1]), max(x[1:], 0.1*v[:2]), sum(x*g), min(x), sqrt(hypot(x[-1], k))]", '
       # comparisons, logic and conditionals (a branch not taken may be NaN: sqrt of x < 0)
       'c: "[where(x > k*v, x, -v), sqrt(x) if x >= 0 else g*x, (x[0] < 0.2) + (0 < v[2] <= 1 or not x[1]), '
       'where(x != x[0], k, 0) - (x == v), (x > 0) and (v < k)]"}}')

ODE = header("ode") + """\
  s:   {type: source.sine, amplitude: 2.0, frequency: 7.0, phase: 0.2}
  b:   {type: continuous.expr, inputs: [u], params: {k: 40.0, c: 1.5, x0: 0.3, w: 5.0},
        states: {x: x0, v: 0.0, q: [1.0, 0.0]},
        derivatives: {x: v, v: "-k*x - c*v + u + 0.1*sin(q[0]) + where(v > 0, -0.2, 0.2)", q: "w*[-q[1], q[0]]"},
        outputs: {y: "[x, v]", energy: "0.5*k*x**2 + 0.5*v**2 + u*cos(w*t) + (x if x > 0 and u <= 1 else 0)"}}
  rec: {type: sink.recorder}
connect:
  - s.out -> b.u
  - b.y -> rec.y
  - b.energy -> rec.energy
"""

FAMILY = {"expressions": {
    "math.expr": math_case(FCN, inputs=("x", "v"), outputs=("y", "z", "c"),
                           b__k=[2.0, -1.0, 0.5], b__g=[[0.5, -1.0, 2.0], [1.0, 1.0, 1.0], [-2.0, 0.3, 0.0]]),
    "continuous.expr": case(ODE, "rec.y", b__k=[40.0, 10.0, 90.0], b__c=[1.5, 0.0, 4.0],
                            b__x0=[0.3, -0.2, 0.0], b__w=[5.0, 2.0, 9.0]),
}}
