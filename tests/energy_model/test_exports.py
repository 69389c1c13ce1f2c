"""The package's lazy export table: every public name resolves, from the module that owns it."""

from __future__ import annotations

import importlib

import pytest

import energy_model

OLD_MODULES = (
    "energy_model.readers",
    "energy_model.reproduce",
    "energy_model.simulation",
    "energy_model.validation",
    "energy_model.model_study",
    "energy_model.gsdc",
    "energy_model.extended",
)


@pytest.mark.parametrize("name", energy_model.__all__)
def test_every_exported_name_resolves(name):
    value = getattr(energy_model, name)
    module = importlib.import_module(f"energy_model.{energy_model._EXPORTS[name]}")
    assert getattr(module, name) is value
    # classes and functions are defined where the table says, not re-exported from elsewhere
    if hasattr(value, "__module__") and callable(value):
        assert value.__module__ == module.__name__


def test_module_all_lists_resolve():
    modules = {f"energy_model.{m}" for m in energy_model._EXPORTS.values()}
    modules |= {"energy_model.io.source", "energy_model.kinematics", "energy_model.trip_energy"}
    for name in sorted(modules):
        module = importlib.import_module(name)
        for public in getattr(module, "__all__", ()):
            assert hasattr(module, public), f"{name}.{public}"


def test_unknown_name_and_dir():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        energy_model.nope  # noqa: B018
    assert set(energy_model.__all__) <= set(dir(energy_model))


@pytest.mark.parametrize("name", OLD_MODULES)
def test_no_module_left_at_an_old_path(name):
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(name)
