"""Plugin registry for planners and trajectory generators (Python entry points).

Built-in and third-party plugins register alike, under the entry-point groups
``quadopt.planners`` and ``quadopt.trajectories``. An entry point names a class (or
factory) that takes its tunable parameters as keyword arguments and carries a
``spec: PluginSpec`` class attribute. Discovery is cached; a plugin that fails to load
is skipped with a warning; an unknown name raises :class:`PluginError` listing the names.
"""

from __future__ import annotations

import enum
import functools
import logging
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import Any

import numpy as np

from quadopt.errors import ParameterError, PluginError

__all__ = ["ParamSpec", "PluginSpec", "Params", "PLANNERS", "TRAJECTORIES", "CONTROLLERS", "names", "load",
           "create", "specs"]

logger = logging.getLogger(__name__)

PLANNERS = "quadopt.planners"
TRAJECTORIES = "quadopt.trajectories"
CONTROLLERS = "quadopt.controllers"

_KINDS = {PLANNERS: "planner", TRAJECTORIES: "trajectory generator", CONTROLLERS: "controller"}


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """A tunable parameter of a plugin, so studies can sweep it without knowing the plugin.

    Attributes:
        name: keyword argument name.
        default: default value (its type is the parameter's: bool, int, float, str or an Enum member;
            None for an optional number, meaning "not set", with ``low``/``high`` for its range).
        low: smallest admissible value (None: unbounded), for numbers.
        high: largest admissible value (None: unbounded), for numbers.
        choices: admissible values, for enumerations (empty: any); with an Enum default, its members.
        description: meaning and unit.
    """

    name: str
    default: Any
    low: float | None = None
    high: float | None = None
    choices: tuple[Any, ...] = ()
    description: str = ""

    def check(self, value: Any, owner: str) -> Any:
        """Return ``value`` converted to the default's type, or raise ParameterError naming ``owner``."""
        if self.choices:
            if value not in self.choices:
                shown = [c.value if isinstance(c, enum.Enum) else c for c in self.choices]
                got = value.value if isinstance(value, enum.Enum) else value
                raise ParameterError(f"{owner}: {self.name} must be one of {shown}, got {got!r}")
            return type(self.default)(value) if isinstance(self.default, enum.Enum) else value
        if value is None and self.default is None:  # "not set" (e.g. no extra bound), where declared
            return None
        if isinstance(self.default, bool):
            if not isinstance(value, (bool, np.bool_)):
                raise ParameterError(f"{owner}: {self.name} must be true or false, got {value!r}")
            return bool(value)
        if isinstance(self.default, (int, float)) or self.low is not None or self.high is not None:
            if isinstance(value, (bool, np.bool_)):  # int(True) would pass silently
                raise ParameterError(f"{owner}: {self.name} must be a number, got {value!r}")
            try:
                x = float(value)
                if isinstance(self.default, int):
                    if x != x or x != int(x):  # NaN, inf (int() overflows) or a fraction
                        raise ValueError
                    x = int(x)
            except (TypeError, ValueError, OverflowError):
                kind = "an integer" if isinstance(self.default, int) else "a number"
                raise ParameterError(f"{owner}: {self.name} must be {kind}, got {value!r}") from None
            if x != x or (self.low is not None and x < self.low) or (self.high is not None and x > self.high):
                raise ParameterError(f"{owner}: {self.name} must lie in [{self.low}, {self.high}], got {value!r}")
            return x
        return value


@dataclass(frozen=True, slots=True)
class PluginSpec:
    """What a planner or generator is and can do.

    Attributes:
        name: registered name.
        description: one line.
        params: tunable parameters.
        capabilities: flags such as ``"optimal"``, ``"anytime"``, ``"deterministic"``,
            ``"continuous-acceleration"``, ``"collision-safe"``.
    """

    name: str
    description: str
    params: tuple[ParamSpec, ...] = ()
    capabilities: frozenset[str] = field(default_factory=frozenset)

    def check_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """Validate the keyword ``params`` against the declared ones; unknown names are an error."""
        known = {p.name: p for p in self.params}
        unknown = sorted(set(params) - set(known))
        if unknown:
            raise ParameterError(f"{self.name}: unknown parameter(s) {unknown}; "
                                 f"known: {sorted(known) or 'none'}")
        return {k: known[k].check(v, self.name) for k, v in params.items()}

    def defaults(self) -> dict[str, Any]:
        """Every declared parameter's default, by name."""
        return {p.name: p.default for p in self.params}

    def bind(self, params: Mapping[str, Any]) -> Params:
        """The validated ``params`` with every other declared parameter at its default.

        The one place a plugin's parameters are checked and defaulted: a plugin's constructor
        calls it with its keyword arguments and reads the result's attributes.

        Raises:
            ParameterError: an unknown name or a value outside its declared range or choices.
        """
        return Params({**self.defaults(), **self.check_params(params)})

    def has_param(self, name: str) -> bool:
        """True when the plugin declares a parameter ``name``."""
        return any(p.name == name for p in self.params)


class Params(Mapping[str, Any]):
    """A plugin's validated parameters (from :meth:`PluginSpec.bind`): read-only, by attribute
    (``params.accel``) or by name (``params["accel"]``).

    Args:
        values: parameter name -> validated value.
    """

    __slots__ = ("_values",)

    def __init__(self, values: Mapping[str, Any]):
        object.__setattr__(self, "_values", dict(values))

    def __getattr__(self, name: str) -> Any:
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f"no parameter {name!r}; parameters: {sorted(self._values)}") from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("plugin parameters are read-only")

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return "Params(" + ", ".join(f"{k}={v!r}" for k, v in self._values.items()) + ")"


@functools.cache
def _entry_points(group: str) -> dict[str, EntryPoint]:
    eps: dict[str, EntryPoint] = {}
    for ep in entry_points(group=group):
        if ep.name in eps:
            logger.warning("plugin: %s %r registered twice (%s and %s); keeping the first",
                           group, ep.name, eps[ep.name].value, ep.value)
            continue
        eps[ep.name] = ep
    return eps


@functools.cache
def _load(group: str, name: str) -> Any | None:
    ep = _entry_points(group)[name]
    try:
        obj = ep.load()
        spec = getattr(obj, "spec", None)
        if not isinstance(spec, PluginSpec):
            raise TypeError("it has no 'spec' attribute of type PluginSpec")
        return obj
    except Exception as exc:  # a broken third-party plugin must not break the rest
        warnings.warn(f"plugin {name!r} ({ep.value}) in {group} failed to load and is skipped: {exc}",
                      RuntimeWarning, stacklevel=3)
        return None


def names(group: str) -> list[str]:
    """Names of the plugins in ``group`` that load, sorted."""
    return sorted(n for n in _entry_points(group) if _load(group, n) is not None)


def load(group: str, name: str) -> Any:
    """The plugin class registered as ``name`` in ``group``.

    Raises:
        PluginError: no such name (the message lists the available ones), or it failed to load.
    """
    if not isinstance(name, str):
        raise PluginError(f"a {_KINDS.get(group, group)} is named by a string, got {type(name).__name__} {name!r:.60}")
    if name not in _entry_points(group):
        kind = _KINDS.get(group, group)
        raise PluginError(f"unknown {kind} {name!r}; available: {', '.join(names(group)) or 'none'}")
    obj = _load(group, name)
    if obj is None:
        raise PluginError(f"plugin {name!r} in {group} is installed but failed to load (see the warning)")
    return obj


def specs(group: str) -> list[PluginSpec]:
    """Specs of every loadable plugin in ``group``, sorted by name."""
    return [load(group, n).spec for n in names(group)]


def create(group: str, name: str, **params: Any) -> Any:
    """Instantiate plugin ``name`` of ``group`` with the keyword ``params``.

    The plugin's constructor validates them (:meth:`PluginSpec.bind`); the property suite of
    :mod:`quadopt.testing` checks that every registered plugin refuses an unknown parameter.
    """
    return load(group, name)(**params)


def clear_cache() -> None:
    """Forget discovered plugins (after installing one in a running process)."""
    _entry_points.cache_clear()
    _load.cache_clear()
