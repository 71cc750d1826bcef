"""Every public function of every public module has a docstring naming each of its arguments
(after python-control's docstrings test): the modules are discovered, so a new one is covered."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

# installed as subpackages of quadopt from folders of their own (pyproject's package-dir)
ROOTS = ("quadopt", "quadopt.planners", "quadopt.trajectories", "quadopt.studies")


def _public_modules() -> list[str]:
    names = set(ROOTS)
    for root in ROOTS:
        for info in pkgutil.walk_packages(importlib.import_module(root).__path__, root + "."):
            if not any(part.startswith("_") for part in info.name.split(".")[1:]):
                names.add(info.name)
    return sorted(names)


MODULES = _public_modules()


def test_discovers_the_plugin_packages():
    assert {"quadopt.planners.grid_astar", "quadopt.trajectories.min_snap_qp", "quadopt.studies.runner",
            "quadopt.controllers.se3", "quadopt.cli.fly"} <= set(MODULES)


def _public_callables(mod):
    for name, obj in vars(mod).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
            continue
        if inspect.isfunction(obj):
            yield name, obj, obj.__doc__
        elif inspect.isclass(obj):
            yield name, obj, obj.__doc__
            for mname, m in vars(obj).items():
                if inspect.isfunction(m) and not mname.startswith("_"):
                    yield f"{name}.{mname}", m, m.__doc__
            init = vars(obj).get("__init__")
            if inspect.isfunction(init):
                yield f"{name}.__init__", init, obj.__doc__  # documented on the class


@pytest.mark.parametrize("modname", MODULES)
def test_public_functions_document_their_arguments(modname):
    mod = importlib.import_module(modname)
    assert mod.__doc__, f"{modname} has no module docstring"
    missing = []
    for name, obj, doc in _public_callables(mod):
        if not doc:
            missing.append(f"{name}: no docstring")
            continue
        if inspect.isclass(obj):
            continue
        for p in inspect.signature(obj).parameters.values():
            if p.name in ("self", "cls", "args", "kwargs") or p.kind is p.VAR_POSITIONAL:
                continue
            if p.name not in doc:
                missing.append(f"{name}: argument {p.name!r} undocumented")
    assert not missing, "\n".join(missing)
