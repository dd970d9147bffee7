"""The block contract checked when a block class is made (issue 14, item 2, in part).

A registered type must define the hooks its kind calls, so that a third-party block
with a missing method fails at import with its name, not in the middle of a run; the
hooks the master and linear fusion call are declared on :class:`Block` itself.
"""

from __future__ import annotations

import pytest

from simwire.block import Block, DiscreteBlock, Param, Port, State, registry


def test_a_continuous_type_without_derivatives_is_refused_at_class_creation():
    with pytest.raises(TypeError, match=r"'test\.no_derivatives'.*does not define derivatives"):
        class NoDerivatives(Block):  # noqa: F841 - made for the error
            type_name = "test.no_derivatives"
            kind = "continuous"
            output_ports = (Port("out", 1),)
            states = (State("x", 1),)

            def outputs(self, t, x, u, p):
                return [x]
    assert "test.no_derivatives" not in registry()


def test_a_discrete_type_without_update_and_a_type_without_outputs_are_refused():
    with pytest.raises(TypeError, match=r"does not define update"):
        class NoUpdate(DiscreteBlock):  # noqa: F841
            type_name = "test.no_update"

            def outputs(self, t, x, u, p):
                return []
    with pytest.raises(TypeError, match=r"does not define outputs"):
        class NoOutputs(Block):  # noqa: F841
            type_name = "test.no_outputs"
    assert not {"test.no_update", "test.no_outputs"} & set(registry())


def test_an_unknown_kind_is_refused_naming_the_known_ones():
    with pytest.raises(TypeError, match="kind 'continous' is not one of static, continuous, discrete, cosim"):
        class Typo(Block):  # noqa: F841
            type_name = "test.typo"
            kind = "continous"

            def outputs(self, t, x, u, p):
                return []


def test_the_probed_hooks_are_declared_with_defaults():
    """What fusion and the master ask of any block, declared on Block (no getattr probes)."""
    blk = registry()["math.saturation"]("sat", {"lower": -1, "upper": 1})
    p = blk.p
    # a nonlinear type keeps the defaults: no linear model, so fusion leaves it alone
    assert blk.linear_model(p) is None and blk.is_linear(p) is True and blk.state_space(p) is None
    # a PID is linear only without output limits: is_linear keeps its model from fusion
    limited = registry()["control.pid"]("pid", {"kp": 2.0, "ki": 1.0, "u_max": 5.0, "u_min": -5.0})
    free = registry()["control.pid"]("pid", {"kp": 2.0, "ki": 1.0})
    assert limited.linear_model(limited.p) is not None and limited.state_space(limited.p) is None
    assert free.state_space(free.p) is not None
    assert Block.member_states is None and Block.open_inputs_keep_start is False and Block.matrix_step is False
    with pytest.raises(NotImplementedError, match="math.saturation has no matrix form"):
        blk.transition(0.1, "rk4")
