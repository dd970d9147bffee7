"""The README's block-library table names real types, and every general-purpose type."""

from __future__ import annotations

import re

from simwire.block import registry

from conftest import REPO

#: the families of general-purpose blocks (the others model the seed studies' plants)
GENERAL = ("source.", "sink.", "linear.", "math.", "logic.", "discontinuity.", "continuous.", "control.pid")
STUDY_SPECIFIC = {"source.cubic", "source.task_trajectory_bldc"}


def _library_table() -> set:
    text = (REPO / "README.md").read_text()
    section = text.split("## Block library", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"`([a-z_]+\.[a-z0-9_]+)`", section))


def test_the_block_library_table_names_registered_types_only():
    named = _library_table()
    known = registry()
    assert named - set(known) == set(), "README names types that do not exist"
    assert not any(getattr(known[t], "internal", False) for t in named)


def test_every_general_purpose_type_is_in_the_block_library_table():
    builtin = {t for t, cls in registry().items() if cls.__module__.startswith("simwire.")
               and not getattr(cls, "internal", False)}
    general = {t for t in builtin if t.startswith(GENERAL)} - STUDY_SPECIFIC
    missing = general - _library_table()
    assert not missing, f"add to README.md's Block library: {sorted(missing)}"
