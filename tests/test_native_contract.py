"""The native engine's registry-wide contract (issue 11): every registered block type has
C, and the native engine equals the Python master to 1e-12 for every block type on a
batched sweep of its parameters, with each fixed-step solver (rk4, heun, euler).

:data:`CASES` maps every registered block type (but the sinks the master handles itself,
``sink.recorder``, ``sink.to_file`` and ``sink.stop``, which are no step of the loop, and
the ``test.*`` types test modules register) to one small diagram: the
block under test (``b`` unless the case says otherwise) driven by sources and plants that
have C, with a continuous block up- or downstream so that every solver stage reads it,
and a 3-member :class:`Batch` sweeping parameters of the block under test.  Where the
block's parameters cannot vary across a batch (strings, integers, files, models, sample
times) the sweep moves a neighbouring source instead; the case says so.

Expected values: the Python master on the same compiled diagram, without fusion (so each
block's own C runs, not a fused group's mat-vecs).  Every recorded column (signals and,
with ``states=True``, the continuous ``.x`` and discrete ``.xd`` states) must agree to
1e-12 relative to the column's size (``max(1, |a|)``), the block under test's
``native()`` must have given C, and the batch members must differ in one of its outputs
(the sweep reached the C).  ``-s`` prints the largest difference per case and family.
More sweeps of a type are in :data:`EXTRA_CASES`.

A new block type without C, or without a case here, fails
:func:`test_every_registered_type_has_a_case_and_c`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from string import Template

import numpy as np
import pytest
import yaml

from simwire.block import Block, registry
from simwire.cbuild import find_compiler
from simwire.diagram import load_diagram

from conftest import DIAGRAMS, run_both_engines
from contract_cases import NEIGHBOURS, Case, case, header, math_case, source_case
from fmu_fixtures import fmus  # noqa: F401 - pytest fixture (the fmu case's lag FMUs), got by name

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

SOLVERS = ["rk4", "heun", "euler"]
TOL = 1e-12
MODEL = DIAGRAMS / "models" / "exo_arm.yaml"


# ----------------------------------------------------------------------------- sources
TABLE_CSV = ("time,a,c\n0.0,0.5,10.0\n0.013,1.0,30.0\n0.05,-0.3,45.0\n0.0505,0.2,-10.0\n"
             "0.09,2.0,5.0\n0.1401,0.1,90.0\n0.2,0.5,10.0\n")

TABLE = header("table") + """\
  b:   {type: source.table, file: $table, columns: {a: a, c: c}, interpolation: cubic, extrapolation: periodic,
        units: {c: deg->rad}, scale: {a: -2.5}, t_offset: 0.021}
  s:   {type: source.sine, amplitude: 1.0, frequency: 6.0}
  sum: {type: math.sum, signs: "++"}
  i_a: {type: linear.integrator}
  i_c: {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - b.a -> [sum.in1, rec.a]
  - s.out -> sum.in2
  - sum.out -> [i_a.in, rec.sum]
  - b.c -> [i_c.in, rec.c]
  - i_a.out -> rec.i_a
  - i_c.out -> rec.i_c
"""

SOURCES = {
    "source.constant": source_case("{type: source.constant, value: [0.5, -1.0]}",
                                   b__value=[[0.5, -1.0], [0.2, 0.1], [-0.4, 0.9]]),
    "source.sine": source_case("{type: source.sine, amplitude: [1.0, 0.5], frequency: [6.0, 11.0], phase: 0.1, bias: 0.2}",
                               b__amplitude=[1.0, 0.7, 1.3], b__frequency=[[6.0, 11.0], [3.0, 2.0], [9.0, 1.0]],
                               b__phase=[0.1, -0.4, 1.0], b__bias=[0.2, 0.0, -0.3]),
    # switching between grid points: the stage at t + h/2 sees it first
    "source.step": source_case("{type: source.step, time: 0.1005, initial: [0.5, 1.0], final: [1.0, -2.0]}",
                               b__time=[0.1005, 0.0, 0.2125], b__final=[[1.0, -2.0], [0.0, 3.0], [2.0, 2.0]]),
    "source.ramp": source_case("{type: source.ramp, slope: 2.0, start: 0.05, initial: -0.2}",
                               b__slope=[2.0, -1.0, 0.5], b__start=[0.05, 0.0, 0.2005], b__initial=[-0.2, 0.0, 1.0]),
    "source.pulse": source_case("{type: source.pulse, amplitude: [1.0, 2.0], period: 0.07, duty: 0.3, delay: 0.01}",
                                b__amplitude=[1.0, 0.5, -2.0], b__period=[0.07, 0.05, 0.1105],
                                b__duty=[0.3, 0.5, 0.9], b__delay=[0.01, 0.0, 0.0305]),
    "source.cubic": source_case("{type: source.cubic, q0: [0.2, -0.5], qf: [1.0, 0.3], tf: 0.13, t0: 0.05}",
                                ports=("pos", "vel", "acc"),
                                b__q0=[[0.2, -0.5], [0.0, 0.0], [-1.0, 2.0]], b__qf=[[1.0, 0.3], [1.5, -1.5], [-1.0, 2.5]],
                                b__tf=[0.1, 0.13, 0.0371], b__t0=[0.0, 0.05, 0.1234]),
    # the table's parameters cannot vary across a batch (the rows come from a file): the
    # sweep moves a sine added to its output (TABLE below)
    "source.table": case(TABLE, "rec.sum", s__amplitude=[1.0, 0.0, -2.0], s__frequency=[6.0, 11.0, 3.0]),
    "source.noise": source_case("{type: source.noise, sample_time: 5e-3, offset: 2e-3, power: [0.01, 0.1], mean: [0.0, 1.0], seed: 3}",
                                b__power=[[0.01, 0.1], [0.5, 0.02], [0.0, 1.0]], b__mean=[0.0, 0.5, -1.0],
                                b__seed=[3, 4, 11]),
    "source.task_trajectory_bldc": source_case("{type: source.task_trajectory_bldc, omega: [5.0, 10.0], rate: 10.0}",
                                               ports=("xd", "xd_dot", "xd_ddot", "xd_dddot"),
                                               b__amplitude=[[0.01, 0.01], [0.02, 0.005], [0.0, 0.03]],
                                               b__omega=[[5.0, 10.0], [3.0, 7.0], [12.0, 1.0]],
                                               b__rate=[10.0, 20.0, 5.0]),  # power: refused batched
}


# ----------------------------------------------------------------------------- math
MATH = {
    "math.gain": math_case("{type: math.gain, k: [[1.0, 0.5, -0.3], [0.4, -1.0, 0.8]]}",
                           b__k=[[[1.0, 0.5, -0.3], [0.4, -1.0, 0.8]], [[0.5, 0.5, 0.5], [1.0, 0.0, -1.0]],
                                 [[2.0, -0.5, 0.3], [0.0, 1.0, 0.8]]]),
    "math.sum": math_case('{type: math.sum, signs: "+-"}', inputs=("in1", "in2"), **NEIGHBOURS),
    "math.product": math_case('{type: math.product, ops: "*/"}', inputs=("in1", "in2"), **NEIGHBOURS),
    "math.mux": math_case("{type: math.mux, n: 2}", inputs=("in1", "in2"), **NEIGHBOURS),
    "math.demux": math_case("{type: math.demux, widths: [1, 2]}", outputs=("out1", "out2"), **NEIGHBOURS),
    "math.selector": math_case("{type: math.selector, indices: [2, -3, 0, 2]}", **NEIGHBOURS),
    "math.saturation": math_case("{type: math.saturation, lower: [-0.6, -0.4, 0.0], upper: [0.5, 0.7, 1.0]}",
                                 b__lower=[[-0.6, -0.4, 0.0], [-0.2, -0.2, -0.2], [-1.0, 0.3, -2.0]],
                                 b__upper=[[0.5, 0.7, 1.0], [0.3, 0.3, 0.3], [2.0, 0.35, 0.0]]),
    "math.deadzone": math_case("{type: math.deadzone, start: -0.2, end: 0.3}",
                               b__start=[-0.2, -0.5, 0.0], b__end=[[0.3, 0.3, 0.3], [0.1, 0.6, 0.9], [1.0, 0.0, 0.2]]),
    # units are no numbers: the sweep moves the source; degF -> K has a scale and an offset
    "math.unit_convert": math_case("{type: math.unit_convert, from: degF, to: K}", **NEIGHBOURS),
}


# ----------------------------------------------------------------------------- linear
TF2 = "{type: linear.tf, num: [20.0], den: [1.0, 3.0, 25.0]}"
LAG = "{type: linear.tf, num: [5.0], den: [1.0, 5.0]}"


def loop_case(block_yaml, plant=TF2, **sweep):
    """The block under test in a feedback loop around a continuous plant ``p``: ``b``
    reads the error (a sine minus ``p``'s output) and drives ``p``."""
    text = header("loop") + f"""\
  ref: {{type: source.sine, amplitude: 1.0, frequency: 9.0, phase: 0.2, bias: 0.3}}
  err: {{type: math.sum, signs: "+-"}}
  b:   {block_yaml}
  p:   {plant}
  rec: {{type: sink.recorder}}
connect:
  - ref.out -> err.in1
  - err.out -> [b.in, rec.err]
  - b.out -> [p.in, rec.u]
  - p.out -> [err.in2, rec.y]
"""
    return case(text, "rec.u", **sweep)


LINEAR = {
    "linear.integrator": loop_case("{type: linear.integrator, x0: 0.1, lower: -0.05, upper: 0.4}", plant=LAG,
                                   b__x0=[0.1, 0.0, -0.03], b__lower=[-0.05, -1.0, -0.04], b__upper=[0.4, 0.1, 2.0]),
    "linear.tf": loop_case("{type: linear.tf, num: [1.0, 3.0], den: [1.0, 4.0, 20.0]}", plant="{type: linear.integrator}",
                           b__num=[[1.0, 3.0], [2.0, 1.0], [0.5, 8.0]],
                           b__den=[[1.0, 4.0, 20.0], [1.0, 2.0, 50.0], [2.0, 1.0, 10.0]]),
    "linear.ss": loop_case("{type: linear.ss, A: [[0, 1], [-30, -2]], B: [[0], [1]], C: [[5, 0.5]], D: [[0.1]], x0: [0.1, 0.0]}",
                           plant=LAG, b__A=[[[0, 1], [-30, -2]], [[0, 1], [-10, -5]], [[-1, 2], [-40, -1]]],
                           b__D=[[[0.1]], [[0.0]], [[0.5]]], b__x0=[[0.1, 0.0], [0.0, 0.0], [-0.2, 0.5]]),
    # a sample time cannot vary across a batch (and the hold has no other parameter):
    # the sweep moves the plant
    "linear.zoh": loop_case("{type: linear.zoh, sample_time: 5e-3, offset: 1e-3}",
                            p__den=[[1.0, 3.0, 25.0], [1.0, 1.0, 40.0], [2.0, 5.0, 10.0]]),
    "linear.unit_delay": loop_case("{type: linear.unit_delay, sample_time: 2e-3, offset: 4e-3, initial: 0.05}",
                                   b__initial=[0.05, 0.0, -0.3]),
    "linear.memory": loop_case("{type: linear.memory, initial: -0.1}", b__initial=[-0.1, 0.2, 0.0]),
    "linear.tf_discrete": loop_case("{type: linear.tf_discrete, num: [2.0, -1.6], den: [1.0, -0.7], "
                                    "sample_time: 5e-3, offset: 1e-3}",
                                    b__num=[[2.0, -1.6], [1.0, -0.5], [3.0, -2.9]],
                                    b__den=[[1.0, -0.7], [1.0, -0.2], [1.0, 0.3]]),
    "linear.ss_discrete": loop_case("{type: linear.ss_discrete, sample_time: 3e-3, offset: 6e-3, "
                                    "A: [[0.9, 0.05], [-0.1, 0.8]], B: [[0.2], [0.1]], C: [[1.5, 0.2]], D: [[0.8]], "
                                    "x0: [0.1, -0.1]}",
                                    b__A=[[[0.9, 0.05], [-0.1, 0.8]], [[0.5, 0.0], [0.2, 0.7]], [[0.0, 0.3], [-0.3, 0.9]]],
                                    b__D=[[[0.8]], [[1.2]], [[0.1]]], b__x0=[[0.1, -0.1], [0.0, 0.0], [1.0, 0.5]]),
}


# ----------------------------------------------------------------------------- control
PID_LOOP = header("pid_loop") + """\
  ref:   {type: source.step, time: 0.0205, initial: 0.1, final: 1.0}
  dist:  {type: source.sine, amplitude: 0.2, frequency: 40.0, phase: 0.3}
  b:     %s
  motor: {type: motor.dc, Jm: 0.1, Bm: 1e-4, Km: 0.633, Kb: 0.633, Ra: 0.3, La: 12e-3, n: 2}
  load:  {type: source.constant, value: 0.3}
  rec:   {type: sink.recorder}
connect:
  - ref.out -> [b.reference, rec.reference]
  - dist.out -> b.in
  - motor.angle -> [b.measurement, rec.angle]
  - b.out -> [motor.voltage, rec.voltage]
  - load.out -> motor.load
  - motor.current -> rec.current
"""


def pid_case(block_yaml, **sweep):
    """A controller ``b`` of a DC motor: reference, measurement and a disturbance on ``in``."""
    return case(PID_LOOP % block_yaml, "rec.voltage", **sweep)


BLDC = header("bldc", stop=0.03, step=1e-4) + """\
  traj:   {type: source.task_trajectory_bldc, omega: [5.0, 10.0], rate: 10.0}
  ctrl:   {type: control.adaptive_bldc_task_space, Kr: [4, 3], Ke: [3, 2], ka: 1,
           theta_d0: [0, 0, 0, 0, 0], theta_m0: [1, 1], theta_a0: [0]}
  motors: {type: motor.bldc, La: [3.6e-3, 0.36e-3], Lb: [27.9e-3, 2.79e-3],
           R: [1.5587, 0.5587], Np: [2, 2], KB: [0.5, 0.5]}
  plant:  {type: plant.planar_2link, p: [3.473, 0.193, 0.242, 5.3, 1.1], l1: 0.127, l2: 0.127,
           q0: [0, pi/2], qdot0: [0, 0]}
  rec:    {type: sink.recorder}
connect:
  - traj.xd -> [ctrl.xd, rec.xd]
  - traj.xd_dot -> ctrl.xd_dot
  - traj.xd_ddot -> ctrl.xd_ddot
  - traj.xd_dddot -> ctrl.xd_dddot
  - plant.q -> [ctrl.q, rec.q]
  - plant.qdot -> [ctrl.qdot, motors.speed, rec.qdot]
  - plant.x -> rec.x
  - motors.Ia -> [ctrl.Ia, rec.Ia]
  - motors.Ib -> [ctrl.Ib, rec.Ib]
  - motors.torque -> [plant.torque, rec.torque]
  - ctrl.Va -> [motors.Va, rec.Va]
  - ctrl.Vb -> [motors.Vb, rec.Vb]
  - ctrl.e -> rec.e
  - ctrl.r -> rec.r
  - ctrl.eta -> rec.eta
  - ctrl.h_hat -> rec.h_hat
"""

CONTROL = {
    "control.pid": pid_case("{type: control.pid, kp: 9.5, ki: 55.3, kd: 0.4, N: 200, u_min: -8, u_max: 3, "
                            "anti_windup: back_calculation, kb: 1.0}",
                            b__kp=[2.0, 9.5, 40.0], b__ki=[0.0, 55.3, 300.0], b__kd=[0.1, 0.4, 0.8],
                            b__N=[100.0, 200.0, 400.0], b__u_max=[3.0, 8.0, 50.0], b__kb=[0.5, 1.0, 4.0]),
    "control.pid_discrete": pid_case("{type: control.pid_discrete, sample_time: 4e-3, offset: 3e-3, kp: 9.0, ki: 60.0, "
                                     "kd: 0.05, u_min: -4.0, u_max: 3.0, anti_windup: clamping, bumpless: true}",
                                     b__kp=[4.0, 9.0, 20.0], b__ki=[0.0, 60.0, 200.0], b__kd=[0.01, 0.05, 0.1],
                                     b__u_max=[2.0, 3.0, 50.0], b__u_min=[-50.0, -4.0, -1.0]),
    "control.pd_discrete": pid_case("{type: control.pd_discrete, sample_time: 2e-3, offset: 1e-3, kp: 6.0, kd: 0.02, "
                                    "u_min: -1.0, u_max: 1.5, bumpless: true}",
                                    b__kp=[2.0, 6.0, 12.0], b__kd=[0.0, 0.02, 0.05], b__u_max=[0.5, 1.5, 40.0]),
    "control.adaptive_bldc_task_space": case(BLDC, "rec.Va", block="ctrl", ctrl__Kr=[[4.0, 3.0], [6.0, 2.0], [2.0, 5.0]],
                                             ctrl__Ke=[[3.0, 2.0], [1.0, 4.0], [5.0, 1.0]], ctrl__ka=[1.0, 0.5, 2.0],
                                             ctrl__Gamma_m=[[1.0], [0.5], [2.0]]),
    "motor.bldc": case(BLDC, "rec.Ia", block="motors", motors__R=[[1.5587, 0.5587], [1.2, 0.7], [1.8, 0.4]],
                       motors__KB=[[0.5, 0.5], [0.45, 0.55], [0.6, 0.4]], motors__Ia0=[0.0, 0.1, -0.2]),
    "plant.planar_2link": case(BLDC, "rec.q", block="plant", plant__p=[[3.473, 0.193, 0.242, 5.3, 1.1],
                                                              [3.0, 0.25, 0.2, 5.0, 1.3], [3.9, 0.15, 0.3, 5.6, 0.9]],
                               plant__qdot0=[[0.0, 0.0], [0.5, -0.5], [-1.0, 0.2]]),
}


# ----------------------------------------------------------------------------- motors, legs
HIP = """\
  hax: {type: source.sine, amplitude: 2.5, frequency: 1.7, phase: 0.4, bias: 0.3}
  hay: {type: source.sine, amplitude: 1.5, frequency: 2.3, phase: -0.2, bias: -0.2}
"""

MOTOR = header("motor") + """\
  v:    {type: source.sine, amplitude: 6.0, frequency: 3.0, bias: 1.0}
  load: {type: source.step, time: 0.1005, initial: 0.0, final: 0.3}
  b:    {type: motor.dc, Jm: 0.1, Bm: 1e-4, Km: 0.633, Kb: 0.633, Ra: 0.3, La: 12e-3, n: 2, theta0: 0.1}
  rec:  {type: sink.recorder}
connect:
  - v.out -> b.voltage
  - load.out -> b.load
  - b.angle -> rec.angle
  - b.speed -> rec.speed
  - b.current -> rec.current
  - b.torque -> rec.torque
"""

LEG = header("leg") + """\
  uh:  {type: source.sine, amplitude: 6.0, frequency: 1.3, phase: 0.2, bias: 1.0}
  uk:  {type: source.step, time: 0.2005, initial: -1.5, final: 2.0}
""" + HIP + """\
  b:   {type: plant.leg_2link, convention: winter, thigh0: 1.87, leg0: 1.47, thigh_rate0: 0.8, leg_rate0: -1.2}
  rec: {type: sink.recorder}
connect:
  - uh.out -> b.hip_torque
  - uk.out -> b.knee_torque
  - hax.out -> b.hip_ax
  - hay.out -> b.hip_ay
  - b.thigh_angle -> rec.thigh
  - b.leg_angle -> rec.leg
  - b.thigh_rate -> rec.thigh_rate
  - b.leg_rate -> rec.leg_rate
  - b.knee_angle -> rec.knee
  - b.knee_rate -> rec.knee_rate
"""

THIGH = """\
  th1: {type: source.sine, amplitude: 0.5, frequency: 1.1, phase: 0.3, bias: 0.2}
  w1:  {type: source.sine, amplitude: 3.46, frequency: 1.1, phase: 1.8708}
  al1: {type: source.sine, amplitude: -23.9, frequency: 1.1, phase: 0.3}
"""

KNEE = header("knee") + THIGH + HIP + """\
  uk:  {type: source.sine, amplitude: 4.0, frequency: 0.9, phase: 0.5, bias: -0.5}
  b:   {type: plant.knee_swing, convention: paper, leg0: -0.1, leg_rate0: 0.7}
  rec: {type: sink.recorder}
connect:
  - uk.out -> b.torque
  - th1.out -> b.thigh_angle
  - w1.out -> b.thigh_rate
  - al1.out -> b.thigh_acc
  - hax.out -> b.hip_ax
  - hay.out -> b.hip_ay
  - b.leg_angle -> rec.leg
  - b.leg_rate -> rec.leg_rate
  - b.knee_angle -> rec.knee
  - b.knee_rate -> rec.knee_rate
"""

# the inverse model's torques drive integrators (the stages read it)
LEG_INVERSE = header("leg_inverse") + THIGH + HIP + """\
  th2: {type: source.sine, amplitude: 0.9, frequency: 1.4, phase: -0.6, bias: -0.3}
  w2:  {type: source.sine, amplitude: 7.92, frequency: 1.4, phase: 0.9708}
  al2: {type: source.sine, amplitude: -69.6, frequency: 1.4, phase: -0.6}
  b:   {type: dynamics.leg_2link_inverse, convention: paper}
  ih:  {type: linear.integrator}
  ik:  {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - th1.out -> b.thigh_angle
  - w1.out -> b.thigh_rate
  - al1.out -> b.thigh_acc
  - th2.out -> b.leg_angle
  - w2.out -> b.leg_rate
  - al2.out -> b.leg_acc
  - hax.out -> b.hip_ax
  - hay.out -> b.hip_ay
  - b.hip_torque -> [ih.in, rec.hip_torque]
  - b.knee_torque -> [ik.in, rec.knee_torque]
  - ih.out -> rec.ih
  - ik.out -> rec.ik
"""

PLANTS = {
    "motor.dc": case(MOTOR, "rec.angle", b__Jm=[0.1, 0.05, 0.2], b__Bm=[1e-4, 0.0, 1e-2], b__Km=[0.633, 0.5, 0.7],
                     b__Kb=[0.633, 0.6, 0.7], b__Ra=[0.3, 0.2, 0.5], b__La=[12e-3, 6e-3, 20e-3],
                     b__n=[2.0, 1.0, 3.0], b__theta0=[0.1, 0.0, -1.0]),
    "plant.leg_2link": case(LEG, "rec.knee", b__m1=[5.67, 4.0, 7.5], b__m2=[3.46, 2.5, 4.2], b__I1=[0.0583, 0.04, 0.09],
                            b__I2=[0.057, 0.03, 0.08], b__a1=[0.1359, 0.12, 0.16], b__a2=[0.2575, 0.2, 0.3],
                            b__l1=[0.314, 0.28, 0.36], b__g=[9.8, 9.81, 1.62], b__leg_rate0=[-1.2, 0.0, 2.0]),
    "plant.knee_swing": case(KNEE, "rec.leg", b__m2=[3.46, 2.5, 4.2], b__I2=[0.057, 0.03, 0.08], b__a2=[0.2575, 0.2, 0.3],
                             b__l1=[0.314, 0.28, 0.36], b__g=[9.8, 9.81, 1.62], b__leg0=[-0.1, 0.4, -0.3]),
    "dynamics.leg_2link_inverse": case(LEG_INVERSE, "rec.hip_torque", b__m1=[5.67, 4.0, 7.5], b__m2=[3.46, 2.5, 4.2],
                                       b__I1=[0.0583, 0.04, 0.09], b__I2=[0.057, 0.03, 0.08],
                                       b__a1=[0.1359, 0.12, 0.16], b__a2=[0.2575, 0.2, 0.3],
                                       b__l1=[0.314, 0.28, 0.36], b__g=[9.8, 9.81, 1.62]),
}


# ----------------------------------------------------------------------------- serial arms
Q3 = "{type: source.sine, amplitude: [1.0, 0.7, 0.5], frequency: [3.0, 5.0, 7.0], phase: [0.1, 0.2, 0.3], bias: [0.2, -1.0, 0.6]}"

SERIAL_FK = header("serial_fk") + f"""\
  s:     {Q3}
  integ: {{type: linear.integrator, x0: [0.3, 1.2, 0.9]}}
  b:     {{type: kinematics.serial_fk, model: $model, unit: mm}}
  rec:   {{type: sink.recorder}}
connect:
  - s.out -> integ.in
  - integ.out -> b.q
  - b.position -> rec.pos
  - b.joints -> rec.joints
  - b.rotation -> rec.rot
"""

# the analytic IK (b) and the numeric one (bn) invert the forward kinematics of a moving pose
SERIAL_IK = header("serial_ik") + f"""\
  s:     {Q3}
  integ: {{type: linear.integrator, x0: [0.3, 1.2, 0.9]}}
  fk:    {{type: kinematics.serial_fk, model: $model, unit: mm}}
  b:     {{type: kinematics.serial_ik, model: $model, unit: mm}}
  bn:    {{type: kinematics.serial_ik, model: $model, unit: mm, method: numeric, q_guess: [0.3, 1.2, 0.9]}}
  rec:   {{type: sink.recorder}}
connect:
  - s.out -> integ.in
  - integ.out -> fk.q
  - fk.position -> [b.position, bn.position]
  - b.q -> rec.q
  - bn.q -> rec.qn
"""

SERIAL_INVERSE = header("serial_inverse") + f"""\
  q:     {Q3}
  qd:    {{type: source.sine, amplitude: [3.0, 3.5, 3.5], frequency: [3.0, 5.0, 7.0], phase: [1.67, 1.77, 1.87]}}
  qdd:   {{type: source.step, time: 0.0505, initial: [0.0, 1.0, -2.0], final: [3.0, -4.0, 5.0]}}
  b:     {{type: dynamics.serial_inverse, model: $model, friction: [0.1, 0.2, 0.3], gravity: [0, 0, -1.62]}}
  integ: {{type: linear.integrator}}
  rec:   {{type: sink.recorder}}
connect:
  - q.out -> b.q
  - qd.out -> b.qdot
  - qdd.out -> b.qddot
  - b.torque -> [integ.in, rec.tau]
  - integ.out -> rec.impulse
"""

SERIAL_ARM = header("serial_arm") + """\
  hold: {type: source.constant, value: [0.0, 0.6, 0.2]}
  dist: {type: source.sine, amplitude: [0.05, 0.1, 0.02], frequency: 4.0}
  tau:  {type: math.sum, signs: "++"}
  b:    {type: plant.serial_arm, model: $model, friction: [0.05, 0.05, 0.02], q0: [0.3, -1.2, 0.8], qdot0: [0.0, 0.5, -0.5]}
  rec:  {type: sink.recorder}
connect:
  - hold.out -> tau.in1
  - dist.out -> tau.in2
  - tau.out -> [b.torque, rec.tau]
  - b.q -> rec.q
  - b.qdot -> rec.qd
  - b.qddot -> rec.qdd
"""

SERIAL_MOTORS = header("serial_arm_motors", stop=0.06, step=2e-4) + """\
  ref:  {type: source.step, time: 0.0201, initial: [0.3, -1.2, 0.8], final: [0.6, -0.8, 0.4]}
  err:  {type: math.sum, signs: "+-"}
  pid:  {type: control.pid, kp: 20.0, ki: 5.0, kd: 0.5, N: 200}
  load: {type: source.constant, value: [0.1, -0.2, 0.05]}
  b:    {type: plant.serial_arm_motors, model: $model, n: [50, 80, 30], Jm: 2e-5, Bm: 1e-6, Km: 0.05,
         Kb: 0.05, Ra: 1.2, La: 1e-3, friction: 0.01, q0: [0.3, -1.2, 0.8]}
  rec:  {type: sink.recorder}
connect:
  - ref.out -> err.in1
  - b.q -> [err.in2, rec.q]
  - err.out -> pid.in
  - pid.out -> [b.voltage, rec.volts]
  - load.out -> b.load
  - b.qdot -> rec.qd
  - b.qddot -> rec.qdd
  - b.current -> rec.i
  - b.torque -> rec.tau
"""

GRAVITY = [[0, 0, -9.81], [0, 0, -1.62], [0.5, 1.0, -9.0]]

SERIAL = {
    # the model is a file and the unit a choice: the sweep moves the joint angles' sources
    "kinematics.serial_fk": case(SERIAL_FK, "rec.pos", s__amplitude=[[1.0, 0.7, 0.5], [2.0, 0.1, 0.3], [0.2, 1.5, 2.0]],
                                 integ__x0=[[0.3, 1.2, 0.9], [0.0, 0.0, 0.0], [-1.0, 2.0, 0.4]]),
    # the model is a file and the options choices: the sweep moves the pose's sources
    "kinematics.serial_ik": case(SERIAL_IK, "rec.q", s__amplitude=[[1.0, 0.7, 0.5], [2.0, 0.1, 0.3], [0.2, 1.5, 2.0]]),
    "dynamics.serial_inverse": case(SERIAL_INVERSE, "rec.tau", b__friction=[[0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [1.0, 0.5, 0.05]],
                                    b__gravity=GRAVITY),
    "plant.serial_arm": case(SERIAL_ARM, "rec.q", b__friction=[[0.05, 0.05, 0.02], [0.0, 0.0, 0.0], [0.5, 0.2, 0.1]],
                             b__q0=[[0.3, -1.2, 0.8], [0.0, 0.0, 0.0], [1.0, -0.5, 1.5]], b__gravity=GRAVITY),
    "plant.serial_arm_motors": case(SERIAL_MOTORS, "rec.q", b__Km=[[0.05] * 3, [0.03] * 3, [0.08, 0.05, 0.02]],
                                    b__n=[[50, 80, 30], [20, 20, 20], [100, 60, 40]], b__La=[1e-3, 2e-3, 5e-4],
                                    b__Ra=[1.2, 0.8, 2.0], b__Jm=[2e-5, 1e-5, 4e-5], b__gravity=GRAVITY),
}


# ----------------------------------------------------------------------------- FMUs
# a PI loop around the FMI 2 lag under test, with an FMI 3 lag downstream of it
FMU = header("fmu", stop=0.5, step=2e-3) + """\
  r:    {type: source.sine, amplitude: 1.0, frequency: 1.5}
  err:  {type: math.sum, signs: "+-"}
  pi:   {type: control.pid, kp: 2.0, ki: 3.0, u_min: -4, u_max: 4}
  hold: {type: source.step, time: 0.3001, final: 0.3}
  b:    {type: fmu, path: $fmu2, start: {K: 1.0, T: 0.2, D: 0.5}}
  b3:   {type: fmu, path: $fmu3, start: {T: 0.1}, step_multiple: 3}
  i:    {type: linear.integrator}
  rec:  {type: sink.recorder}
connect:
  - r.out -> err.in1
  - err.out -> pi.in
  - pi.out -> [b.u, rec.u]
  - hold.out -> [b.hold, b3.hold]
  - b.y -> [err.in2, rec.y]
  - b.yd -> [b3.u, i.in, rec.yd]
  - b.steps -> rec.steps
  - b3.y -> rec.y3
  - b3.yv -> rec.yv3
  - i.out -> rec.i
"""

# the input's value is set by an exported FMU between steps (zeros here) and its width is
# an integer: the sweep moves the sine it is added to
EXPORT_INPUT = header("export_input") + """\
  b:   {type: fmu.export_input, width: 2}
  s:   {type: source.sine, amplitude: [1.0, 0.5], frequency: [6.0, 11.0]}
  sum: {type: math.sum, signs: "+-"}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - b.out -> [sum.in1, rec.b]
  - s.out -> sum.in2
  - sum.out -> [i.in, rec.sum]
  - i.out -> rec.i
"""

FMUS = {
    "fmu": case(FMU, "rec.y", b__start__K=[0.5, 1.0, 2.0], b__start__D=[0.0, 0.5, 1.0]),
    "fmu.export_input": case(EXPORT_INPUT, "rec.sum", s__amplitude=[[1.0, 0.5], [0.2, 2.0], [-1.0, 0.0]]),
}


# Sweeps that fail in both engines alike (a crash before the first step, not a difference
# between the engines): left out of CASES, kept here strictly xfailed so that a fix shows.
#: more sweeps of a type (its initial estimates: their batching once crashed both engines)
EXTRA_CASES = {
    "control.adaptive_bldc_task_space[theta_m0]": case(
        BLDC, "rec.Va", block="ctrl", ctrl__theta_m0=[[1.0, 1.0], [0.8, 1.2], [1.1, 0.9]]),
}

FAMILIES = {"sources": SOURCES, "math": MATH, "linear": LINEAR, "control and BLDC": CONTROL,
            "motors and legs": PLANTS, "serial arms": SERIAL, "FMUs": FMUS}
# the families kept in modules of their own (tests/contract_cases.py says how)
for _module in sorted(Path(__file__).parent.glob("native_cases_*.py")):
    FAMILIES.update(importlib.import_module(_module.stem).FAMILY)
CASES: dict = {t: c for family in FAMILIES.values() for t, c in family.items()}


# ----------------------------------------------------------------------------- helpers
def contract_types() -> set:
    """The registered block types under the contract (not the sinks the master handles
    itself, ``Block.records`` and ``Block.stops_run``: they have no step of their own)."""
    return {t for t, cls in registry().items()
            if not (cls.records or cls.stops_run) and not t.startswith("test.")}


@dataclass
class Files:
    """Where a case's diagram goes, and the FMU builder (got only when a case needs it)."""

    folder: object
    fmus: object


def diagram(c: Case, files: Files):
    """The case's diagram, written into ``files.folder`` and loaded."""
    subs = {"model": str(MODEL)}
    if "$table" in c.diagram:
        (files.folder / "table.csv").write_text(TABLE_CSV)
        subs["table"] = "table.csv"
    if "$fmu" in c.diagram:
        factory = files.fmus()
        # outputs declared to depend on no input: the loop through b.y is no algebraic loop
        # (deps=False no longer does: undeclared dependencies mean every input, FMI's default)
        subs["fmu2"], subs["fmu3"] = (str(factory.lag(2, feedthrough=False)),
                                      str(factory.lag(3, feedthrough=False)))
    path = files.folder / "d.yaml"
    path.write_text(Template(c.diagram).substitute(subs))
    return load_diagram(path)


def columns(result, name):
    """A recorded signal as ``(time, member, element)``."""
    return result.signal(name)


def max_relative_difference(py, nat):
    """The largest difference of any recorded column, relative to ``max(1, |column|)``."""
    assert py.names == nat.names and np.array_equal(py.time, nat.time)
    worst, where = 0.0, None
    for name in py.names:
        a, b = columns(py, name), columns(nat, name)
        assert a.shape == b.shape, name
        assert np.all(np.isfinite(a)), name
        scale = np.maximum(1.0, np.max(np.abs(a), axis=0))          # per (member, element)
        rel = float(np.max(np.abs(a - b) / scale))
        if rel >= worst:
            worst, where = rel, name
    return worst, where


def params(cases):
    out = []
    for key, c in cases.items():
        for solver in SOLVERS:
            marks = [pytest.mark.xfail(strict=True, reason=reason, raises=raises)
                     for solvers, reason, raises in c.xfail if solver in solvers]
            out.append(pytest.param(key, solver, id=f"{key}-{solver}", marks=marks))
    return out


def check(block_type, c, solver, monkeypatch, files):
    """Python against native on the case's sweep: the contract's assertions."""
    cls = registry()[block_type]
    produced = []                      # what native() gave for the block under test
    real = cls.native

    def spy(self, p, batch):
        code = real(self, p, batch)
        if self.name == c.block:
            produced.append(code)
        return code
    monkeypatch.setattr(cls, "native", spy)

    py, nat = run_both_engines(diagram(c, files), batch=c.batch, solver=solver, fuse=False,
                               run={"states": c.states})
    assert nat.meta["engine"] == "native" and py.meta["engine"] == "python"
    assert produced and all(code is not None for code in produced), \
        f"{block_type}: native() of block {c.block!r} gave no C"
    assert py.batch == nat.batch == c.batch.size
    worst, where = max_relative_difference(py, nat)
    assert worst <= TOL, f"{block_type} ({solver}): {where} differs by {worst:.3e} relative"
    # the sweep reached the C: the members differ in an output of the block under test
    spread = float(np.max(np.ptp(columns(nat, c.moves), axis=1)))
    assert spread > 1e-6, f"{block_type}: the batch members do not differ in {c.moves}"


# ----------------------------------------------------------------------------- the contract
def test_every_registered_type_has_a_case_and_c():
    registered = contract_types()
    assert set(CASES) == registered, (f"without a case: {sorted(registered - set(CASES))}; "
                                      f"not registered: {sorted(set(CASES) - registered)}")
    classes = registry()
    without_c = sorted(t for t in registered if classes[t].native is Block.native)
    assert not without_c, f"block types without C (Block.native not overridden): {without_c}"
    # each case's block under test is of its type
    for key, c in {**CASES, **EXTRA_CASES}.items():
        assert yaml.safe_load(c.diagram)["blocks"][c.block]["type"] == key.split("[")[0], key


@pytest.mark.parametrize("block_type,solver", params(CASES))
def test_native_equals_python(block_type, solver, tmp_path, monkeypatch, request):
    check(block_type, CASES[block_type], solver, monkeypatch,
          Files(tmp_path, lambda: request.getfixturevalue("fmus")))


@pytest.mark.parametrize("key,solver", params(EXTRA_CASES))
def test_more_sweeps(key, solver, tmp_path, monkeypatch, request):
    check(key.split("[")[0], EXTRA_CASES[key], solver, monkeypatch,
          Files(tmp_path, lambda: request.getfixturevalue("fmus")))


