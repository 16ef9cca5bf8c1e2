"""Every field of every dataclass in the library is read somewhere.

A field nobody reads is a setting a user can change without effect, so it misleads.
"Read" means the field's name appears as an attribute access (``cfg.name``) or a string
constant (``getattr(cfg, "name")``, ``replace(**{"name": ...})``) in the library or the
notebooks; the declaration ``name: int = 0`` is neither, so it does not count. Fields that exist only to keep runs on
different data apart in the results cache are listed in ``KEY_ONLY`` with the reason.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import pkgutil
from pathlib import Path

import pytest

import thesislib

ROOT = Path(thesislib.__file__).resolve().parent
NOTEBOOKS = ROOT.parent / "notebooks"

KEY_ONLY = {
    "thesislib.training.TrainRun.dataset_tag":
        "names the data source (ExORL files or a collection) so different data never share a cache key",
}


def _reads(paths) -> set[str]:
    """Names read as attributes or named by a string constant in ``paths``."""
    found: set[str] = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute):
                found.add(node.attr)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                found.add(node.value)
    return found


def unread_fields(classes, paths) -> list[str]:
    reads = _reads(paths)
    return [f"{c.__module__}.{c.__qualname__}.{f.name}"
            for c in classes for f in dataclasses.fields(c) if f.name not in reads]


def library_dataclasses() -> list[type]:
    out: list[type] = []
    for info in pkgutil.walk_packages(thesislib.__path__, "thesislib."):
        module = importlib.import_module(info.name)
        out += [obj for obj in vars(module).values()
                if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == info.name]
    return sorted(set(out), key=lambda c: (c.__module__, c.__qualname__))


def test_every_config_field_is_read():
    classes = library_dataclasses()
    assert len(classes) > 30  # the walk found the configs (FBConfig, TrainRun, the chapters' grids, ...)
    paths = [*ROOT.rglob("*.py"), *NOTEBOOKS.glob("*.py")]
    unread = [name for name in unread_fields(classes, paths) if name not in KEY_ONLY]
    assert not unread, f"fields no code reads (remove them, or read them): {unread}"


def test_key_only_fields_exist():
    fields = {f"{c.__module__}.{c.__qualname__}.{f.name}"
              for c in library_dataclasses() for f in dataclasses.fields(c)}
    assert set(KEY_ONLY) <= fields, "KEY_ONLY names a field that is gone: drop it from the list"


def test_the_check_finds_an_unread_field(tmp_path):
    @dataclasses.dataclass
    class Probe:
        used_field_xyz: int = 0
        never_read_field_xyz: int = 0

    src = tmp_path / "user.py"
    src.write_text("def f(p):\n    return p.used_field_xyz\n")
    assert unread_fields([Probe], [src]) == [f"{Probe.__module__}.{Probe.__qualname__}.never_read_field_xyz"]


@pytest.mark.parametrize("name", sorted(KEY_ONLY))
def test_key_only_fields_have_a_reason(name):
    assert len(KEY_ONLY[name]) > 20


def test_presets_only_assemble_configs_declared_elsewhere():
    """Each config lives beside the code that reads it; ``presets`` declares only the
    :class:`~thesislib.presets.Preset` that bundles them."""
    import thesislib.presets as presets

    declared = [obj.__qualname__ for obj in vars(presets).values()
                if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == presets.__name__]
    assert declared == ["Preset"]
    assert {"FBConfig", "ConservativeConfig", "BuildingsConfig"} <= set(presets.__all__)  # re-exported


def test_fb_config_is_the_union_of_its_parts():
    from thesislib.agents import FBConfig
    from thesislib.agents.fb import FBConservatismConfig, FBModelConfig, FBTrainConfig
    from thesislib.agents.memory import MemoryModelConfig
    from thesislib.agents.sf import HILPConfig, USFConfig
    from thesislib.training import EvalProtocolConfig

    parts = (FBModelConfig, FBTrainConfig, FBConservatismConfig, MemoryModelConfig, USFConfig, HILPConfig,
             EvalProtocolConfig)
    names = [f.name for p in parts for f in dataclasses.fields(p)]
    assert len(names) == len(set(names)), "two parts declare the same field"
    assert set(names) == {f.name for f in dataclasses.fields(FBConfig)}
    cfg = FBConfig()
    assert all(isinstance(cfg, p) for p in parts)
    assert dataclasses.replace(cfg, d=7, memory="s4d", eval_every=3).d == 7
