"""Seed 000's numbers, importable without sympy.

The block declarations of :mod:`simwire.blocks.bldc` need the paper's parameters as
defaults, and the symbolic model (:mod:`simwire.blocks._planar_model`, which imports
sympy) needs them too; keeping them here lets the block library be listed and compiled
without importing sympy until a BLDC block is actually prepared.
"""

#: the paper's dynamic parameters (68)-(70)
PAPER_P = (3.473, 0.193, 0.242, 5.3, 1.1)
