"""The keys of a study point (:attr:`~quadopt.studies.spec.RunSpec.params`): which point key names
the plugin of each parameter table, and whether a key reaches the point's mission."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["PLUGIN_KIND", "applies"]

#: The point key naming the plugin of each parameter table.
PLUGIN_KIND = {"planner_params": "planner", "trajectory_params": "trajectory", "controller_params": "controller"}


def applies(params: Mapping[str, Any], key: str) -> bool:
    """Whether the parameter ``key`` of a point reaches its mission: False for one plugin's own
    parameter (``controller_params.mpc.horizon_s``) on a point that flies another plugin of that kind."""
    group, dot, sub = key.partition(".")
    if dot and group in PLUGIN_KIND and "." in sub:
        return params.get(PLUGIN_KIND[group]) == sub.rpartition(".")[0]
    return True
