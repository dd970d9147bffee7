"""Caches of generated code key on everything that made the code: the source and the
compiler's flags for shared objects, the generators' own source for derived models."""

from __future__ import annotations

import os

import pytest

from simwire import cbuild
from simwire.robotics import arm as arm_module
from simwire.robotics.spec import load_spec

from conftest import DIAGRAMS

SOURCE = "double twice(double x) { return 2.0 * x; }\n"


def test_the_test_session_uses_a_private_cache():
    assert os.environ["SIMWIRE_CACHE"] != str(cbuild.Path.home() / ".cache" / "simwire")
    assert cbuild.cache_dir().is_relative_to(os.environ["SIMWIRE_CACHE"])


@pytest.mark.skipif(cbuild.find_compiler() is None, reason="needs a C compiler (apt-get install gcc)")
def test_a_shared_object_is_rebuilt_when_the_flags_change(monkeypatch):
    first = cbuild.build_cached(SOURCE, prefix="t")
    assert cbuild.build_cached(SOURCE, prefix="t") == first       # cached
    monkeypatch.setattr(cbuild, "CFLAGS", cbuild.CFLAGS + ("-O1",))
    assert cbuild.build_cached(SOURCE, prefix="t") != first


def test_generator_key_follows_the_generator_source(tmp_path):
    gen = tmp_path / "gen.py"
    gen.write_text("x = 1\n")
    before = cbuild.generator_key(gen)
    assert cbuild.generator_key(gen) == before
    gen.write_text("x = 2\n")
    assert cbuild.generator_key(gen) != before


def test_an_arm_model_is_derived_again_when_its_generator_changes(tmp_path, monkeypatch):
    """A cached derivation must not survive an edit of derive.py / codegen.py."""
    spec = load_spec(DIAGRAMS / "models" / "exo_arm.yaml")
    fake = tmp_path / "derive.py"
    fake.write_text("# generator, first version\n")
    monkeypatch.setattr(arm_module, "_GENERATORS", [fake])
    monkeypatch.setattr(arm_module, "_LOADED", {})
    derived = []
    real_load = arm_module.cache.load

    def load(key, generate, folder=None):
        module, cached = real_load(key, generate, folder)
        derived.append(not cached)
        return module, cached
    monkeypatch.setattr(arm_module.cache, "load", load)
    arm_module.SerialArm.from_spec(spec, folder=tmp_path)
    arm_module._LOADED.clear()
    arm_module.SerialArm.from_spec(spec, folder=tmp_path)      # same generator: from the cache
    fake.write_text("# generator, second version\n")
    arm_module._LOADED.clear()
    arm_module.SerialArm.from_spec(spec, folder=tmp_path)      # changed: derived again
    assert derived == [True, False, True]
