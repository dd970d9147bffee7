"""Serial manipulators from a modified-DH table and per-link inertial data.

Kinematics (every frame, the end effector, its Jacobian) and dynamics (``M(q)``,
``C(q, qd)`` from Christoffel symbols, ``G(q)``, inverse and forward dynamics, energies)
are derived symbolically once with sympy, printed as vectorized numpy code and cached on
disk by a hash of the model (see :mod:`simwire.robotics.cache`).

Typical use::

    from simwire.robotics import load_arm
    arm = load_arm("diagrams/models/exo_arm.yaml")
    arm.end_effector([[0.3, 1.2, 0.9]])          # (1, 3) in m
    arm.inverse(q, qd, qdd)                       # (B, n) joint torques in N*m
"""

from .arm import GENERATOR_VERSION, SerialArm, load_arm
from .spec import ArmSpec, Frame, inertia_tensor, load_spec, parse_spec

__all__ = ["ArmSpec", "Frame", "GENERATOR_VERSION", "SerialArm", "inertia_tensor", "load_arm",
           "load_spec", "parse_spec"]
