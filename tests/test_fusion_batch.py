"""Fusing a batch: the group's matrices are built for all members at once, and must be
those of each member fused alone (the member-by-member construction it replaced)."""

import numpy as np
import pytest

from simwire.compiler import Batch, compile as compile_model
from simwire.diagram import load_diagram
from simwire.fusion import FusedLinear
from simwire.sweep import parse_sweeps


def fused_block(model):
    (blk,) = [b for b in model.blocks.values() if isinstance(b, FusedLinear)]
    return blk


def member_matrices(blk, k):
    pick = (lambda M: M[k]) if blk.batched else (lambda M: M)
    return [pick(blk.A), pick(blk.C_all)] + [pick(b) for b in blk.Bs] + [pick(d) for d in blk.D_all]


@pytest.mark.parametrize("name, sweeps", [
    ("motor_pid", ["pid.kp=[1, 9.5, 40]", "motor.Jm=[0.05, 0.1]"]),
    ("exo_pid", ["pid.kd=[0.2, 0.4084]", "m2.La=[0.006, 0.012, 0.024]"]),
])
def test_batched_fusion_equals_each_member_fused_alone(name, sweeps):
    overrides = {"time.stop": 1} if name == "exo_pid" else {"time.stop": 0.01}
    batch = parse_sweeps(sweeps)
    batched = fused_block(compile_model(load_diagram(name, overrides=overrides), batch=batch))
    assert batched.batched and batched.A.shape[0] == batch.size
    for k in range(batch.size):
        single = {key: values[k] for key, values in batch.values.items()}
        alone = fused_block(compile_model(load_diagram(name, overrides={**overrides, **single})))
        for got, want in zip(member_matrices(batched, k), member_matrices(alone, 0)):
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)


def test_a_block_without_batched_matrices_is_fused_member_by_member(monkeypatch):
    """A block whose state_space cannot take batched parameters still fuses correctly."""
    from simwire.blocks.control import PID
    original = PID.state_space

    def unbatched_only(self, p):
        if p.batched:
            raise TypeError("this block's model takes one member at a time")
        return original(self, p)
    monkeypatch.setattr(PID, "state_space", unbatched_only)
    overrides = {"time.stop": 0.01}
    batch = Batch(2, {"pid.kp": [2.0, 7.0]})
    batched = fused_block(compile_model(load_diagram("motor_pid", overrides=overrides), batch=batch))
    for k, kp in enumerate([2.0, 7.0]):
        alone = fused_block(compile_model(load_diagram("motor_pid", overrides={**overrides, "pid.kp": kp})))
        for got, want in zip(member_matrices(batched, k), member_matrices(alone, 0)):
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)
