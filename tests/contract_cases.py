"""Builders of the block contract's cases (tests/test_native_contract.py).

A family of block types may keep its cases in a module of its own, ``tests/native_cases_<family>.py``
defining ``FAMILY = {"family name": {type: Case}}``; test_native_contract collects every such
module, so adding a family touches no shared table.
"""

from __future__ import annotations

from dataclasses import dataclass

from simwire.compiler import Batch


@dataclass(frozen=True)
class Case:
    """One block type's diagram (YAML; ``$model``, ``$table``, ``$fmu2``, ``$fmu3``
    stand for the exoskeleton arm's model, a CSV written next to the diagram and the
    lag FMUs of tests/fmu_fixtures.py) and its sweep."""

    diagram: str
    batch: Batch
    moves: str                # a recorded output of the block under test the sweep must move
    block: str = "b"          # the block under test
    states: bool = True       # record the states too
    xfail: tuple = ()         # ((solvers, reason, exception), ...): known failures, strict


def case(diagram, moves, block="b", states=True, xfail=(), **sweep):
    """A :class:`Case` sweeping ``sweep`` (``"b__k"`` for ``b.k``, ``"b__start__K"`` for
    ``b.start.K``) over 3 members."""
    values = {key.replace("__", "."): value for key, value in sweep.items()}
    assert all(len(v) == 3 for v in values.values())
    return Case(diagram, Batch(size=3, values=values), moves, block, states, xfail)


def header(name, stop=0.3, step=1e-3):
    return f"name: {name}\ntime: {{stop: {stop}, step: {step}, solver: rk4}}\nblocks:\n"


# each source drives an integrator (every stage reads it at t, t + h/2, t + h)
def source_case(block_yaml, ports=("out",), **sweep):
    ports_yaml = "".join(f"  i_{p}: {{type: linear.integrator}}\n" for p in ports)
    connect = "".join(f"  - b.{p} -> [i_{p}.in, rec.{p}]\n  - i_{p}.out -> rec.i_{p}\n" for p in ports)
    text = (header("src") + f"  b: {block_yaml}\n" + ports_yaml + "  rec: {type: sink.recorder}\n"
            + "connect:\n" + connect)
    return case(text, f"rec.{ports[0]}", **sweep)


# ----------------------------------------------------------------------------- math
# a sine (and a ramp, for two inputs) feed the block under test, integrators read its outputs
def math_case(block_yaml, inputs=("in",), outputs=("out",), **sweep):
    ramp = ("  r:   {type: source.ramp, slope: [2.0, -1.0, 0.5], start: 0.05, initial: [0.8, 1.5, -1.2]}\n"
            if len(inputs) > 1 else "")
    if not ramp:
        sweep.pop("r__slope", None)
    text = header("math") + f"""\
  s:   {{type: source.sine, amplitude: [1.0, 0.6, 0.8], frequency: [6.0, 11.0, 4.0], phase: [0.1, 0.2, 0.3], bias: [0.1, -0.3, 0.5]}}
{ramp}  b:   {block_yaml}
  rec: {{type: sink.recorder}}
"""
    text += "".join(f"  i_{o}: {{type: linear.integrator}}\n" for o in outputs)
    text += "connect:\n" + "".join(f"  - {src}.out -> b.{port}\n" for src, port in zip("sr", inputs))
    text += "".join(f"  - b.{o} -> [i_{o}.in, rec.{o}]\n  - i_{o}.out -> rec.i_{o}\n" for o in outputs)
    return case(text, f"rec.{outputs[-1]}", **sweep)


# signs, ops, widths, n and indices are no numbers: the sweep moves the sources
NEIGHBOURS = {"s__amplitude": [1.0, 0.3, 2.0], "r__slope": [[2.0, -1.0, 0.5], [0.0, 1.0, 1.0], [-3.0, 0.5, 2.0]]}
