"""Seed 001's Table 3.3 and appendices B and C against simwire's model (issue 13).

The thesis's formulas are transcribed as plain numpy in benchmarks/exo_appendices.py (the
independent implementation); the model is the sympy derivation of
diagrams/models/exo_arm.yaml.  Each entry the module calls correct must agree to 1e-12
relative; each listed typo must disagree as printed and agree when corrected.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from simwire.report import ReportSection
from simwire.robotics import load_arm

from benchmarks import exo_appendices as ea

ARM = load_arm(ea.MODEL)
TOL = 1e-12


def test_table_3_3_rows_on_the_thesis_own_kinematics():
    # left sides from the thesis's eq. (3.12), not from simwire: the table against itself
    for pose in ea.POSES[1:]:
        R, P = ea.fk_mm(pose)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, P
        rows, printed_2 = ea.table_3_3(T, pose)
        for number, lhs, printed, corrected, note in rows:
            assert abs(lhs - corrected) < 1e-9, number
            if note:                                     # a listed typo really is one
                assert abs(lhs - printed) > 1e-3, number
            else:
                assert abs(lhs - printed) < 1e-9, number
        assert abs(printed_2 - rows[1][1]) > 1e-3        # row 2's left side as printed (r21 C2)


def test_ik_section_reproduces_the_poses():
    section = ea.ik_section()
    assert isinstance(section, ReportSection) and len(section.tables) == 2
    assert {r[-1] for r in section.tables[1].rows} == {"reproduced"}
    verdicts = {r[0]: r[4] for r in section.tables[0].rows}
    assert [n for n, v in verdicts.items() if v != "agrees as printed"] == [1, 2, 5, 6, 9, 13, 14]
    assert "disagrees" not in verdicts.values()


@pytest.fixture(scope="module")
def numbers():
    return ea.bc_numbers()


def entry_error(numbers, name, key):
    i, j = divmod(ea.ENTRIES.index(name), 3)
    model = np.array([M[i, j] for M in numbers["M"]])
    thesis = np.array([B[i, j] for B in numbers[key]])
    return np.abs(thesis - model).max() / np.abs(model).max()


@pytest.mark.parametrize("name", [e for e in ea.ENTRIES if e not in ea.B_FIXES])
def test_appendix_b_entries_agree_as_printed(numbers, name):
    assert entry_error(numbers, name, "B") < TOL


@pytest.mark.parametrize("name", list(ea.B_FIXES))
def test_appendix_b_typos_disagree_as_printed_and_agree_corrected(numbers, name):
    assert entry_error(numbers, name, "B") > 1e-4
    assert entry_error(numbers, name, "B_fixed") < TOL


def test_the_model_mass_matrix_is_symmetric_and_free_of_theta1_unlike_printed_d23_d33():
    q = np.radians([[20, 70, 55], [-140, 70, 55]])          # theta1 alone changes
    M = ARM.mass(q)
    assert np.abs(M[0] - M[1]).max() < 1e-15 and np.abs(M[0] - M[0].T).max() < 1e-15
    printed = [ea.b_matrix(qq).real for qq in q]
    assert abs(printed[0][1, 2] - printed[1][1, 2]) > 1e-6 and abs(printed[0][2, 2] - printed[1][2, 2]) > 1e-6


def test_appendix_b_sign_convention_is_the_one_that_fits_best():
    q = np.radians(ea.GENERIC)
    M = ARM.mass(q)

    def agreeing(const):
        B = np.array([ea.b_matrix(qq, const=const).real for qq in q])
        return int(np.sum(np.abs(B - M).max(axis=0) / np.abs(M).max(axis=0) < TOL))
    best = agreeing(ea.B_CONST)
    assert best == 9 - len(ea.B_FIXES)
    for flips in itertools.product([1, -1], repeat=3):
        if flips != (1, 1, 1):
            const = dict(ea.B_CONST, **{k: ea.B_CONST[k] * f for k, f in zip(("d3", "y2", "y3"), flips)})
            assert agreeing(const) < best, flips


def test_appendix_c_coefficients_are_the_textbook_christoffel_form():
    # c^k_ij = dD_kj/dq_i - 1/2 dD_ij/dq_k for all 27 printed formulas
    for (k, i, j), first_second in ea.C_PRINTED.items():
        assert first_second == ((k, j, i), (i, j, k)), (k, i, j)


def test_appendix_c_gives_the_model_coriolis_torques(numbers):
    for dM, dB, dBf, qd, Cqd in zip(numbers["dM"], numbers["dB"], numbers["dB_fixed"], numbers["qd"],
                                    numbers["Cqd"]):
        scale = np.abs(Cqd).max()
        assert np.abs(ea.c_vector(dM, qd) - Cqd).max() < TOL * scale
        assert np.abs(ea.c_vector(dBf, qd) - Cqd).max() < 1e-11 * scale
    # appendix B's errors carry into C as printed
    worst = max(np.abs(ea.c_vector(dB, qd) - Cqd).max() / np.abs(Cqd).max()
                for dB, qd, Cqd in zip(numbers["dB"], numbers["qd"], numbers["Cqd"]))
    assert worst > 1e-3


def test_complex_step_derivative_of_appendix_b_matches_the_model(numbers):
    # the corrected appendix B differentiated by the complex step = the model's dM/dq
    for dM, dBf in zip(numbers["dM"], numbers["dB_fixed"]):
        assert np.abs(dBf - dM).max() < 1e-12 * np.abs(dM).max()


def test_appendix_bc_section(numbers):
    section = ea.appendix_bc_section_from(numbers)
    assert ea.appendix_bc_section().tables[0].rows == section.tables[0].rows     # the public entry
    assert isinstance(section, ReportSection) and len(section.tables) == 3
    verdicts = {r[0]: r[6] for r in section.tables[0].rows}
    assert {n for n, v in verdicts.items() if v.startswith("typo")} == set(ea.B_FIXES)
    assert "disagrees" not in verdicts.values()
    assert {r[-1] for r in section.tables[1].rows} == {"agrees"}
    assert {r[-1] for r in section.tables[2].rows} == {"agrees"}


def test_with_the_products_of_inertia_the_corrected_entries_agree(numbers):
    # appendix E's products put into appendix B and into a model derived with them
    for k, name in enumerate(ea.ENTRIES):
        i, j = divmod(k, 3)
        model = np.array([M[i, j] for M in numbers["M_products"]])
        fixed = np.array([B[i, j] for B in numbers["B_products_fixed"]])
        assert np.abs(fixed - model).max() < TOL * np.abs(model).max(), name
    # D12's product term is a typo of its own: with only the sign of its last term fixed,
    # it still disagrees; D21 prints the right form
    q = np.radians(ea.GENERIC[0])
    v = ea._vars(q, ea.B_CONST_PRODUCTS)
    terms = ea.appendix_b(v)["D12"]
    sign_only = sum(terms) - 2 * terms[-1]
    model = numbers["M_products"][0][0, 1]
    assert abs(sign_only - model) > 1e-4 * abs(model)
    assert abs(sum(ea.appendix_b(v)["D21"]) - model) < TOL * abs(model)
