"""Every public function of the core and planning modules has a docstring naming each of its arguments."""

from __future__ import annotations

import importlib
import inspect

import pytest

MODULES = ["quadopt.planners", "quadopt.planners.pruning", "quadopt.planners.grid_astar", "quadopt.planners.python_astar",
           "quadopt.planners.ompl_planners", "quadopt.planners._voxel_graph", "quadopt.plots", "quadopt.cli.plan",
           "quadopt.world", "quadopt.occupancy", "quadopt.vehicle", "quadopt.dynamics", "quadopt.control",
           "quadopt.sim", "quadopt.metrics", "quadopt.linear", "quadopt.step", "quadopt.trajectory",
           "quadopt.plugin", "quadopt.planning", "quadopt.errors", "quadopt.cli", "quadopt.cli._common",
           "quadopt.cli.step", "quadopt.cli.listing"]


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
