"""Study specifications: a TOML file -> a validated, frozen :class:`StudySpec` -> its runs.

A spec names the worlds, planners and trajectory generators to combine, fixes any
:class:`quadopt.pipeline.FlyConfig` field, and sweeps any of them on a cartesian grid::

    [study]
    name = "margin_vs_accel"
    worlds = ["maze1"]
    planners = ["astar"]
    trajectories = ["bangbang", "minsnap"]
    controllers = ["se3"]     # the compared controllers (default: the report's se3)
    repeats = 2               # runs per parameter point; repeat k has one seed at every point
    seed = 0                  # study seed; every run's seed derives from it
    time_limit_s = 1.0        # any FlyConfig field may be fixed here

    [sweep]                   # cartesian grid, in file order
    margin = [0.15, 0.2, 0.3]
    accel = [0.5, 1.0, 1.5, 3.0]
    "plant.mass_scale" = [1.0, 1.1]
    "trajectory_params.max_speed" = [2.0, 5.0]
    "controller_params.kp_z" = [11.0, 20.0]
    plant = ["nominal", "hardware-like"]     # named plants of studies/hardware.py

    [plant]                   # fixed plant keys (quadopt.vehicle.PLANT_KEYS)
    mocap_noise_m = 0.0005

    [planner_params]          # fixed parameters, given to every planner of the study
    [trajectory_params]       # fixed parameters, given to every generator of the study
    [controller_params]       # fixed parameters, given to every controller of the study
    [controller_params.mpc]   # a sub-table named for one of the study's plugins: its own parameters
    horizon_s = 0.5           # (swept as "controller_params.mpc.horizon_s" in a study of mpc alone)

Everything is validated once, in :func:`spec_from_mapping`, before anything runs: unknown
tables or keys, wrong types, bad values, unknown worlds, planners, generators or plant keys,
plugin parameters outside their declared ranges, an empty sweep list, and every grid point's
FlyConfig, plant and planning problem (a start inside an inflated obstacle) are a
:class:`~quadopt.errors.StudyError` naming the file, the table and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import os
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from quadopt import plugin
from quadopt.errors import QuadoptError, ResourceLimitError, StudyError, WorldError
from quadopt.generation import TimeAllocation
from quadopt.jsonable import read_bytes_limited
from quadopt.pipeline import DEFAULT_CONTROLLER, FlyConfig
from quadopt.pruning import PruningMethod
from quadopt.resources import check_memory
from quadopt.studies.hardware import PLANT_PRESETS
from quadopt.studies.point_keys import PLUGIN_KIND, applies
from quadopt.vehicle import PLANT_KEYS, make_plant
from quadopt.world import load_world, shipped_worlds, world_digest

__all__ = ["StudySpec", "RunSpec", "load_spec", "spec_from_mapping", "shipped_specs", "config_for",
           "SWEEPABLE"]

logger = logging.getLogger(__name__)

_PARAM_TABLES = ("planner_params", "trajectory_params", "controller_params")
_TABLES = ("study", "sweep", "plant") + _PARAM_TABLES
_STUDY_OWN = ("name", "description", "worlds", "planners", "trajectories", "controllers", "repeats", "seed")
# FlyConfig fields a study does not take as plain keys: they have their own keys or tables.
_RESERVED = {"world": "[study] worlds", "planner": "[study] planners", "trajectory": "[study] trajectories",
             "controller": "[study] controllers",
             "seed": "[study] seed and repeats", "plant": "the [plant] table or \"plant.KEY\" sweep keys",
             "planner_params": "the [planner_params] table or \"planner_params.KEY\" sweep keys",
             "trajectory_params": "the [trajectory_params] table or \"trajectory_params.KEY\" sweep keys",
             "controller_params": "the [controller_params] table or \"controller_params.KEY\" sweep keys"}
_MAX_SEED = 2**31 - 1
#: Most runs a study may have unless raised (``--max-runs``): about 1 KB of memory each while it runs.
DEFAULT_MAX_RUNS = 1_000_000
#: Memory a run takes in the runner (its point, id, seed and record), bytes, for the refusal message.
BYTES_PER_RUN = 1_000


def _number(value: Any, rule: str, ok: Callable[[float], bool]) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"must be a number {rule}")
    x = float(value)
    if not (math.isfinite(x) and ok(x)):
        raise ValueError(f"must be a number {rule}")
    return x


def _positive(value: Any) -> float:
    return _number(value, "> 0", lambda x: x > 0)


def _nonnegative(value: Any) -> float:
    return _number(value, ">= 0", lambda x: x >= 0)


def _resolution(value: Any) -> float | tuple[float, float, float]:
    """One number, or three (m); three equal numbers are that one number (the same grid, the same point)."""
    if isinstance(value, list):
        if len(value) != 3:
            raise ValueError("must be one number > 0 or a list of three (m)")
        three = tuple(_positive(v) for v in value)
        return three[0] if len(set(three)) == 1 else three  # type: ignore[return-value]
    return _positive(value)


def _point3(value: Any) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ValueError("must be a list of three numbers (x, y, z in m)")
    return tuple(_number(v, "(finite)", lambda x: True) for v in value)  # type: ignore[return-value]


def _times(value: Any) -> str:
    if value not in tuple(TimeAllocation):
        raise ValueError(f"must be one of {', '.join(repr(t.value) for t in TimeAllocation)}")
    return str(value)


def _pruning(value: Any) -> str:
    if value not in tuple(PruningMethod):
        raise ValueError(f"must be one of {', '.join(repr(m.value) for m in PruningMethod)}")
    return str(value)


#: FlyConfig fields a study can fix or sweep, with the check that converts each value.
#: A FlyConfig field not listed here (added later) is passed through and checked by FlyConfig.
SWEEPABLE: dict[str, Callable[[Any], Any]] = {
    "accel": _positive,
    "margin": _nonnegative,
    "resolution": _resolution,
    "times": _times,
    "time_limit_s": _positive,
    "settle_time_s": _nonnegative,
    "goal_tolerance_m": _positive,
    "start": _point3,
    "goal": _point3,
    "preroll_s": _nonnegative,
    "pruning": _pruning,
}

#: Plugin parameters a study sets through FlyConfig fields instead (one parameter, one place):
#: the pipeline overrides them, and the records name them by the FlyConfig field.
_PLUGIN_RESERVED = {("trajectory_params", "accel"): "the accel key of [study] or [sweep]",
                    ("trajectory_params", "times"): "the times key of [study] or [sweep]",
                    ("planner_params", "seed"): "[study] seed and repeats"}


def _fly_fields() -> list[str]:
    return [f.name for f in fields(FlyConfig) if f.name not in _RESERVED]


def _jsonable(value: Any) -> Any:
    return [_jsonable(v) for v in value] if isinstance(value, (tuple, list)) else value


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: a parameter point and a repeat index (picklable).

    Attributes:
        run_id: stable id, a hash of the point, the repeat index and the study seed.
        study: study name.
        repeat: repeat index, 0-based.
        seed: the run's seed (planner sampling and motion-capture noise), derived from the
            study seed and the repeat index alone: every point of one repeat has the same seed,
            so two runs that differ only in what is compared (a planner, a controller, a plant)
            also share their sampler's seed and their noise (common random numbers), and a
            paired difference is the compared thing's, not the noise's.
        params: the point: ``world`` (as the spec names it: a shipped name, or a file's path as
            written, so that the point, its id and its label do not depend on where the study
            folder is), ``planner``, ``trajectory``, ``controller``, FlyConfig fields, and
            ``plant.KEY``, ``planner_params.KEY``, ``trajectory_params.KEY``,
            ``controller_params.KEY`` entries (JSON-able).
        world_path: the world file the run flies (resolved against the spec's folder, else the
            working folder); empty for a shipped world.
        world_digest: :func:`quadopt.world.world_digest` of the world's content when the spec was
            read (part of the run id): the run flies that content or none
            (:func:`quadopt.studies.runner.run_batch` checks it).
    """

    run_id: str
    study: str
    repeat: int
    seed: int
    params: dict[str, Any]
    world_path: str = ""
    world_digest: str = ""

    def config(self) -> FlyConfig:
        """The mission of this run."""
        return config_for(self.params, self.seed, self.world_path)


def config_for(params: dict[str, Any], seed: int, world_path: str = "") -> FlyConfig:
    """The FlyConfig of a parameter point (as in :attr:`RunSpec.params`) with ``seed``, flying the
    world file ``world_path`` when given (else the point's ``world``)."""
    kw: dict[str, Any] = {"plant": {}, "planner_params": {}, "trajectory_params": {}, "controller_params": {}}
    own: dict[tuple[str, str], Any] = {}
    for key, value in params.items():
        group, dot, sub = key.partition(".")
        if key == "plant":  # a named plant; plant.KEY entries refine it
            kw["plant"] = {**PLANT_PRESETS[value], **kw["plant"]}
        elif dot and group in PLUGIN_KIND and "." in sub:  # NAME.KEY: for the plugin NAME alone
            if applies(params, key):
                own[group, sub.rpartition(".")[2]] = value
        elif dot:
            kw[group][sub] = value
        elif key in ("resolution", "start", "goal") and isinstance(value, list):
            kw[key] = tuple(value)
        else:
            kw[key] = value
    for (group, k), value in own.items():  # a plugin's own value over the one every plugin gets
        kw[group][k] = value
    if world_path:
        kw["world"] = world_path
    return FlyConfig(seed=seed, **kw)


def _point_key(params: dict[str, Any]) -> str:
    return json.dumps(params, sort_keys=True, separators=(",", ":"))


def _run_seed(repeat: int, study_seed: int) -> int:
    digest = hashlib.sha256(f"repeat={repeat}|seed={study_seed}".encode()).hexdigest()
    return int(digest[:8], 16) & 0x3FFFFFFF  # 30 bits: inside every planner's declared seed range


def _run_id(point_key: str, repeat: int, study_seed: int) -> str:
    # the run's seed is part of its id: records flown with another seed are other runs
    text = f"{point_key}|repeat={repeat}|seed={study_seed}|run_seed={_run_seed(repeat, study_seed)}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class StudySpec:
    """A validated study: what to combine, what is fixed, what is swept.

    Attributes:
        name: study name (records carry it).
        source: where the spec came from (a path or a label).
        description: free text.
        worlds: world names or JSON paths.
        planners: planner names.
        trajectories: generator names.
        controllers: controller names.
        repeats: runs per parameter point.
        seed: study seed.
        fixed: FlyConfig fields fixed for every run, as (key, value) pairs.
        plant: fixed plant keys, (key, value) pairs.
        planner_params: fixed planner parameters, (key, value) pairs.
        trajectory_params: fixed generator parameters, (key, value) pairs.
        controller_params: fixed controller parameters, (key, value) pairs.
        sweep: swept keys and their values, in file order.
        raw: the parsed mapping the spec was built from (for the output folder's record).
        world_digests: (world, :func:`quadopt.world.world_digest` of its content) pairs.
        world_paths: (world, the file it names, resolved) pairs of the worlds that are files.
        notes: what the spec does that its labels do not say (a plant key replacing a named
            plant's value), as sentences; ``summary.md`` repeats them.
    """

    name: str
    source: str
    description: str
    worlds: tuple[str, ...]
    planners: tuple[str, ...]
    trajectories: tuple[str, ...]
    repeats: int
    seed: int
    fixed: tuple[tuple[str, Any], ...]
    plant: tuple[tuple[str, float], ...]
    planner_params: tuple[tuple[str, Any], ...]
    trajectory_params: tuple[tuple[str, Any], ...]
    controllers: tuple[str, ...]
    controller_params: tuple[tuple[str, Any], ...]
    sweep: tuple[tuple[str, tuple[Any, ...]], ...]
    raw: dict[str, Any]
    world_digests: tuple[tuple[str, str], ...] = ()
    world_paths: tuple[tuple[str, str], ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def n_points(self) -> int:
        """Parameter points: worlds x planners x trajectories x controllers x the sweep grid
        (counted, not built)."""
        n = len(self.worlds) * len(self.planners) * len(self.trajectories) * len(self.controllers)
        for _, values in self.sweep:
            n *= len(values)
        return n

    @property
    def n_runs(self) -> int:
        """Runs: points x repeats."""
        return self.n_points * self.repeats

    @property
    def swept_keys(self) -> tuple[str, ...]:
        """Keys that vary between points (world, planner, trajectory when several, and the sweep)."""
        keys = [k for k, v in (("world", self.worlds), ("planner", self.planners),
                               ("trajectory", self.trajectories), ("controller", self.controllers)) if len(v) > 1]
        return tuple(keys + [k for k, _ in self.sweep])

    def points(self) -> list[dict[str, Any]]:
        """Every parameter point, in a stable order (worlds, planners, trajectories, controllers, then
        the sweep)."""
        base: dict[str, Any] = {k: _jsonable(v) for k, v in self.fixed}
        base.update({f"plant.{k}": v for k, v in self.plant})
        base.update({f"planner_params.{k}": _jsonable(v) for k, v in self.planner_params})
        base.update({f"trajectory_params.{k}": _jsonable(v) for k, v in self.trajectory_params})
        base.update({f"controller_params.{k}": _jsonable(v) for k, v in self.controller_params})
        keys = [k for k, _ in self.sweep]
        out = []
        for world, planner, traj, ctrl in itertools.product(self.worlds, self.planners, self.trajectories,
                                                            self.controllers):
            for combo in itertools.product(*(v for _, v in self.sweep)):
                p = {"world": world, "planner": planner, "trajectory": traj, "controller": ctrl, **base}
                p.update({k: _jsonable(v) for k, v in zip(keys, combo)})
                out.append(p)
        return out

    def runs(self) -> list[RunSpec]:
        """Every run: each point ``repeats`` times, with stable ids and derived seeds. A run's id
        covers its point, its repeat index, the study seed and the content of its world, so a
        world file edited in place gives new runs (not the old records)."""
        out = []
        digests, paths = dict(self.world_digests), dict(self.world_paths)
        for p in self.points():
            key = f"{_point_key(p)}|world={digests.get(p['world'], '')}"
            for r in range(self.repeats):
                rid = _run_id(key, r, self.seed)
                out.append(RunSpec(run_id=rid, study=self.name, repeat=r, seed=_run_seed(r, self.seed),
                                   params=p, world_path=paths.get(p["world"], ""),
                                   world_digest=digests.get(p["world"], "")))
        return out


class _Checker:
    """Builds StudyErrors that name the file, the table and the key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, table: str, key: str | None, rule: str) -> StudyError:
        where = f"[{table}]" if key is None else f"[{table}] {key}"
        return StudyError(f"{self.source}: {where}: {rule}")

    def value(self, table: str, key: str, value: Any, check: Callable[[Any], Any]) -> Any:
        try:
            return check(value)
        except QuadoptError as exc:
            raise self.fail(table, key, str(exc)) from None
        except (ValueError, TypeError) as exc:
            raise self.fail(table, key, f"{exc}, got {value!r}") from None

    def names(self, table: str, key: str, value: Any, known: Callable[[], list[str]] | None,
              kind: str) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
            raise self.fail(table, key, f"must be a non-empty list of {kind} names, got {value!r}")
        if len(set(value)) != len(value):
            raise self.fail(table, key, f"lists a {kind} twice: {value!r}")
        if known is not None:
            avail = known()
            bad = [v for v in value if v not in avail]
            if bad:
                raise self.fail(table, key, f"unknown {kind} {bad[0]!r}; available: {', '.join(avail)}")
        return tuple(value)


def _plugin_check(group: str, name: str, params: dict[str, Any]) -> dict[str, Any]:
    return plugin.load(group, name).spec.check_params(params)


def _world_check(source_dir: Path | None, digests: dict[str, str], paths: dict[str, str]) -> Callable[[str], str]:
    """A check of a world as the spec names it, which records its content's digest and, for a file
    (relative to the spec's folder, else to the working folder), the resolved path."""
    def check(name: str) -> str:
        if name in shipped_worlds():
            digests[name] = world_digest(load_world(name))
            return name
        name = os.path.normpath(name)  # "./worlds/a.json" and "worlds/a.json" are one world, one name
        for candidate in ([source_dir / name] if source_dir is not None else []) + [Path(name)]:
            if candidate.exists() and not candidate.is_file() and not candidate.is_dir():
                raise WorldError(f"{name}: not a regular file (a FIFO, a device or a socket); a study reads each "
                                 "world more than once (the spec, every worker), so name a JSON file")
            if candidate.is_file():
                paths[name] = str(candidate.resolve())
                digests[name] = world_digest(load_world(paths[name]))
                return name
        load_world(name)  # raises the WorldError listing the shipped worlds
        return name
    return check


def spec_from_mapping(data: dict[str, Any], source: str = "<study>", source_dir: Path | None = None,
                      check_problems: bool = True, max_runs: int | None = None) -> StudySpec:
    """Validate a parsed study mapping (the TOML's tables) and build its :class:`StudySpec`.

    Args:
        data: the tables ``study``, ``sweep``, ``plant``, ``planner_params``, ``trajectory_params``,
            ``controller_params``.
        source: the file name (or a label) errors name.
        source_dir: folder relative world paths are resolved against (the spec file's).
        check_problems: also pose every point's planning problem (catches a start or goal
            inside an obstacle inflated by a swept margin).
        max_runs: refuse a study of more runs than this (default :data:`DEFAULT_MAX_RUNS`),
            counted before any point is built.
    Raises:
        StudyError: anything that would make a run fail to start; the message names
            ``source``, the table and the key.
    """
    c = _Checker(source)
    max_runs = DEFAULT_MAX_RUNS if max_runs is None else int(max_runs)
    if not isinstance(data, dict):
        raise c.fail("study", None, "a study spec must be a mapping of tables")
    for table in data:
        if table not in _TABLES:
            raise c.fail(table, None, f"unknown table; known: {', '.join(f'[{t}]' for t in _TABLES)}")
        if not isinstance(data[table], dict):
            raise c.fail(table, None, f"must be a table, got {data[table]!r}")
    study = data.get("study")
    if study is None:
        raise c.fail("study", None, "missing; a spec needs a [study] table with at least a name")
    fly_fields = _fly_fields()
    for key in study:
        if key in _RESERVED and key not in _STUDY_OWN:
            raise c.fail("study", key, f"not a study key; use {_RESERVED[key]}")
        if key not in _STUDY_OWN and key not in fly_fields:
            raise c.fail("study", key, f"unknown key; known: {', '.join(_STUDY_OWN + tuple(fly_fields))}")
    name = study.get("name")
    if not isinstance(name, str) or not name.strip() or any(ch in name for ch in "/\\") or name in (".", "..") \
            or not name.isprintable():  # a NUL, a newline, a direction override: not a folder's or a title's
        raise c.fail("study", "name", f"must be a non-empty string of printable characters without slashes (not . "
                     f"or ..), got {name!r}")
    description = study.get("description", "")
    if not isinstance(description, str):
        raise c.fail("study", "description", f"must be a string, got {description!r}")
    digests: dict[str, str] = {}
    world_paths: dict[str, str] = {}
    world_check = _world_check(source_dir, digests, world_paths)
    worlds = c.names("study", "worlds", study.get("worlds", ["maze1"]), None, "world")
    worlds = tuple(c.value("study", "worlds", w, world_check) for w in worlds)
    files = [world_paths.get(w, w) for w in worlds]  # one file under two spellings is one world
    twice = [w for w, f in zip(worlds, files) if files.count(f) > 1]
    if twice:
        raise c.fail("study", "worlds", f"names one world twice: {' and '.join(repr(w) for w in twice)}")
    planners = c.names("study", "planners", study.get("planners", ["astar"]),
                       lambda: plugin.names(plugin.PLANNERS), "planner")
    trajectories = c.names("study", "trajectories", study.get("trajectories", ["minsnap"]),
                           lambda: plugin.names(plugin.TRAJECTORIES), "trajectory generator")
    controllers = c.names("study", "controllers", study.get("controllers", [DEFAULT_CONTROLLER]),
                          lambda: plugin.names(plugin.CONTROLLERS), "controller")
    repeats = study.get("repeats", 1)
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise c.fail("study", "repeats", f"must be an integer >= 1, got {repeats!r}")
    seed = study.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= _MAX_SEED:
        raise c.fail("study", "seed", f"must be an integer in [0, {_MAX_SEED}], got {seed!r}")
    fixed = tuple((k, c.value("study", k, v, SWEEPABLE.get(k, lambda x: x)))
                  for k, v in study.items() if k in fly_fields)

    for k in data.get("plant", {}):
        if k not in PLANT_KEYS:
            raise c.fail("plant", k, f"unknown plant key; known: {', '.join(PLANT_KEYS)}")
    plant = tuple((k, c.value("plant", k, v, _plant_value(k))) for k, v in data.get("plant", {}).items())
    names = {"planner_params": planners, "trajectory_params": trajectories, "controller_params": controllers}
    p_params, t_params, c_params = (_plugin_params(c, t, data.get(t, {}), names[t]) for t in _PARAM_TABLES)

    sweep: list[tuple[str, tuple[Any, ...]]] = []
    fixed_keys = ({k for k, _ in fixed} | {f"plant.{k}" for k, _ in plant}
                  | {f"planner_params.{k}" for k, _ in p_params} | {f"trajectory_params.{k}" for k, _ in t_params}
                  | {f"controller_params.{k}" for k, _ in c_params})
    for key, values in data.get("sweep", {}).items():
        group, dot, sub = key.partition(".")
        if key == "plant":  # named plants (studies/hardware.py), e.g. ["nominal", "hardware-like"]
            check = _plant_preset
        elif key in _RESERVED:
            raise c.fail("sweep", key, f"cannot be swept here; use {_RESERVED[key]}")
        elif dot and group == "plant":
            if sub not in PLANT_KEYS:
                raise c.fail("sweep", key, f"unknown plant key {sub!r}; known: {', '.join(PLANT_KEYS)}")
            check = _plant_value(sub)
        elif dot and group in _PARAM_TABLES and sub:
            own, dotted, param = sub.rpartition(".")
            if dotted and own not in names[group]:
                raise c.fail("sweep", key, f"{own!r} is not one of this study's {PLUGIN_KIND[group]}s "
                             f"({', '.join(names[group])}); \"{group}.NAME.KEY\" sweeps a parameter of NAME alone")
            if dotted and len(names[group]) > 1:
                raise c.fail("sweep", key, f"sweeps a parameter of {own} alone in a study comparing "
                             f"{len(names[group])} {PLUGIN_KIND[group]}s: the others' runs would repeat one flight "
                             f"at every value (and count as pairs each time); fix it in [{group}.{own}], or sweep "
                             f"it in a study of {own} alone")
            if (group, param) in _PLUGIN_RESERVED:
                raise c.fail("sweep", key, f"use {_PLUGIN_RESERVED[group, param]} instead (one parameter, one place)")
            check = lambda v: v  # noqa: E731 - checked against every plugin below
        elif not dot and key in fly_fields:
            check = SWEEPABLE.get(key, lambda v: v)
        else:
            raise c.fail("sweep", key, "unknown key; sweep a FlyConfig field "
                         f"({', '.join(fly_fields)}), \"plant.KEY\" ({', '.join(PLANT_KEYS)}), "
                         "\"planner_params.KEY\", \"trajectory_params.KEY\" or \"controller_params.KEY\"")
        if key in fixed_keys:
            raise c.fail("sweep", key, "is also fixed in another table; fix it or sweep it, not both")
        if dot and group in _PARAM_TABLES:  # one parameter, one place: not generic and a plugin's own too
            clash = sorted(k for k in fixed_keys | {k for k, _ in sweep}
                           if k != key and _generic_and_own(f"{group}.", k, key))
            if clash:
                raise c.fail("sweep", key, f"{param} is also set as {clash[0]}; set it in one place (every "
                             f"{PLUGIN_KIND[group]}'s value, or each one's own)")
        if not isinstance(values, list):
            raise c.fail("sweep", key, f"must be a list of values, got {values!r}")
        if not values:
            raise c.fail("sweep", key, "empty list: a sweep needs at least one value")
        checked = tuple(c.value("sweep", key, v, check) for v in values)
        if len(set(map(_value_key, checked))) != len(checked):
            raise c.fail("sweep", key, f"lists a value twice: {values!r}")
        sweep.append((key, checked))

    notes = _refined_presets(c, plant, sweep)
    spec = StudySpec(name=name, source=source, description=description, worlds=worlds, planners=planners,
                     trajectories=trajectories, repeats=repeats, seed=seed, fixed=fixed, plant=plant,
                     planner_params=p_params, trajectory_params=t_params, controllers=controllers,
                     controller_params=c_params, sweep=tuple(sweep), raw=data,
                     world_digests=tuple(sorted(digests.items())), world_paths=tuple(sorted(world_paths.items())),
                     notes=notes)
    if spec.n_runs > max_runs:
        raise c.fail("sweep" if spec.sweep else "study", None,
                     f"{spec.n_runs:.3g} runs ({spec.n_points:.3g} points x {repeats} repeats) exceed the limit of "
                     f"{max_runs:,} (about {spec.n_runs * BYTES_PER_RUN / 1e9:.3g} GB to hold them); sweep fewer "
                     "values, or raise the limit with --max-runs")
    try:  # the runs (and, before them, the points) are built in memory
        check_memory(f"the {spec.n_runs:.3g} runs of study {name!r}", spec.n_runs * BYTES_PER_RUN,
                     "sweep fewer values or fewer repeats")
    except ResourceLimitError as exc:
        raise c.fail("sweep" if spec.sweep else "study", None, str(exc)) from None
    _check_points(spec, c, check_problems)
    return spec


def _value_key(v: Any) -> str:
    """What makes two swept values the same one: 2 and 2.0 are, True and 1 are not."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return repr(float(v))
    return json.dumps(v, sort_keys=True, default=repr)


def _plugin_params(c: _Checker, table: str, given: dict[str, Any], plugins: Sequence[str]
                   ) -> tuple[tuple[str, Any], ...]:
    """A plugin parameter table's entries as (key, value): ``KEY`` for every plugin of the study,
    ``NAME.KEY`` from a sub-table ``[table.NAME]`` for the plugin NAME alone."""
    out: list[tuple[str, Any]] = []
    for k, v in given.items():
        if isinstance(v, dict):
            if k not in plugins:
                raise c.fail(table, k, f"a sub-table holds the parameters of one of this study's "
                             f"{PLUGIN_KIND[table]}s ({', '.join(plugins)}); {k!r} is none of them")
            for name, value in v.items():
                if isinstance(value, dict) or "." in name:
                    raise c.fail(f"{table}.{k}", name, "a plugin's table holds its parameters by name, one level "
                                 "deep (no sub-table or dotted key inside it)")
            out.extend((f"{k}.{name}", value) for name, value in v.items())
        elif "." in k:  # "se3.kp_z" = 9: one way to write a plugin's own parameter, checked like the others
            own, _, param = k.partition(".")
            if own in plugins and param and "." not in param:
                raise c.fail(table, k, f"write a parameter of one {PLUGIN_KIND[table]} in its sub-table, "
                             f"[{table}.{own}] {param} = ...")
            raise c.fail(table, k, f"a parameter name has no dot; the parameters of one of this study's "
                         f"{PLUGIN_KIND[table]}s ({', '.join(plugins)}) go in its sub-table [{table}.NAME]")
        else:
            out.append((k, v))
    for k, _ in out:
        if (table, k.rpartition(".")[2]) in _PLUGIN_RESERVED:
            raise c.fail(table, k, f"use {_PLUGIN_RESERVED[table, k.rpartition('.')[2]]} instead "
                         "(one parameter, one place)")
        both = next((g for g, _ in out if g != k and _generic_and_own("", g, k)), None)
        if both is not None:
            raise c.fail(table, k, f"is also given as {both}; set it in one place (every "
                         f"{PLUGIN_KIND[table]}'s value, or each one's own)")
    return tuple(out)


def _generic_and_own(prefix: str, a: str, b: str) -> bool:
    """Whether the parameter keys ``a`` and ``b`` (``prefix`` then ``KEY`` or ``NAME.KEY``) set one
    parameter both for every plugin and for one of them."""
    pa, _, ka = a.removeprefix(prefix).rpartition(".")
    pb, _, kb = b.removeprefix(prefix).rpartition(".")
    return a.startswith(prefix) and b.startswith(prefix) and ka == kb and (pa == "") != (pb == "")


def _refined_presets(c: _Checker, plant: Sequence[tuple[str, float]],
                     sweep: Sequence[tuple[str, tuple[Any, ...]]]) -> tuple[str, ...]:
    """Warn (and return the sentences) where a fixed ``[plant]`` key or a swept ``plant.KEY``
    replaces a value a swept named plant sets: its runs fly the refined plant but keep the
    preset's name."""
    notes: list[str] = []
    names = next((values for key, values in sweep if key == "plant"), ())
    given = [(f"[plant] {k} = {v!r}", k, v) for k, v in plant]
    given += [(f"the swept \"plant.{key[6:]}\"", key[6:], None) for key, _ in sweep if key.startswith("plant.")]
    for name in names:
        for where, k, v in given:
            if k in PLANT_PRESETS[name] and v != PLANT_PRESETS[name][k]:
                notes.append(f"{where} replaces {name}'s {k} = {PLANT_PRESETS[name][k]:g} in its runs, which are "
                             f"still labelled {name}")
                logger.warning("%s: %s", c.source, notes[-1])
    return tuple(notes)


def _plant_preset(value: Any) -> str:
    if value not in PLANT_PRESETS:
        raise ValueError(f"must name a plant of studies/hardware.py: {', '.join(PLANT_PRESETS)}")
    return str(value)


def _plant_value(key: str) -> Callable[[Any], float]:
    def check(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError("must be a number")
        make_plant(**{key: value})  # the vehicle's own range checks, one rule per key
        return float(value)
    return check


def _where_set(table: str, keys: Any, swept: dict[str, Any]) -> tuple[str, str | None]:
    """The table and keys that set ``keys`` of ``table`` (its own table, or the sweep when one of
    them is swept as ``table.KEY`` or as a plain key), for an error message."""
    in_sweep = [k for k in (*(f"{table}.{k}" for k in keys), *keys) if k in swept]
    if in_sweep:
        return "sweep", ", ".join(in_sweep)
    return (table, ", ".join(keys)) if keys else ("study", None)


def _check_points(spec: StudySpec, c: _Checker, check_problems: bool) -> None:
    """Build every point's FlyConfig, plant, plugin parameters and (optionally) planning problem."""
    from quadopt.planning import PlanningProblem

    seen_plants: set[str] = set()
    seen_plugins: set[str] = set()
    seen_problems: set[str] = set()
    world_paths = dict(spec.world_paths)
    for p in spec.points():
        swept = {k: p[k] for k in spec.swept_keys if k in p}
        where = ", ".join(f"{k} = {v!r}" for k, v in swept.items()) or "the fixed values"
        table = "sweep" if spec.sweep else "study"
        key = ", ".join(k for k, _ in spec.sweep) or None
        try:
            cfg = config_for(p, 0, world_paths.get(p["world"], ""))
        except (QuadoptError, TypeError, ValueError) as exc:
            raise c.fail(table, key, f"at {where}: {exc}") from None
        pk = json.dumps(cfg.plant, sort_keys=True)
        if pk not in seen_plants:
            seen_plants.add(pk)
            try:
                make_plant(**cfg.plant)
            except QuadoptError as exc:
                raise c.fail(*_where_set("plant", cfg.plant, swept), f"at {where}: {exc}") from None
        for group, name, params, tname in ((plugin.PLANNERS, cfg.planner, dict(cfg.planner_params), "planner_params"),
                                           (plugin.TRAJECTORIES, cfg.trajectory, cfg.generator_params(),
                                            "trajectory_params"),
                                           (plugin.CONTROLLERS, cfg.controller, dict(cfg.controller_params),
                                            "controller_params")):
            k = json.dumps([group, name, params], sort_keys=True, default=repr)
            if k in seen_plugins:
                continue
            seen_plugins.add(k)
            try:
                _plugin_check(group, name, params)
            except QuadoptError as exc:
                raise c.fail(*_where_set(tname, params, swept), f"for {name!r} at {where}: {exc}") from None
        if check_problems:
            k = json.dumps([cfg.world, cfg.resolution, cfg.margin, cfg.start, cfg.goal])
            if k in seen_problems:
                continue
            seen_problems.add(k)
            try:
                PlanningProblem.from_world(load_world(cfg.world), start=cfg.start, goal=cfg.goal,
                                           resolution=cfg.resolution, margin=cfg.margin).require_motion()
            except QuadoptError as exc:
                query = ("start", "goal", "margin", "resolution")
                swept_q = [k for k, _ in spec.sweep if k in query]
                fixed_q = [k for k, _ in spec.fixed if k in query]
                qt, qk = ("sweep", swept_q) if swept_q else ("study", fixed_q or ["worlds"])
                raise c.fail(qt, ", ".join(qk), f"at world {cfg.world!r}, {where}: {exc}") from None


def shipped_specs() -> list[str]:
    """Names of the study specs shipped in the ``studies`` package, sorted."""
    root = resources.files("quadopt.studies")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_spec(name_or_path: str | Path, check_problems: bool = True, max_runs: int | None = None) -> StudySpec:
    """Load and validate a study spec from a TOML file or a shipped spec's name, ``name_or_path``
    (``check_problems`` and ``max_runs`` as :func:`spec_from_mapping`).

    Raises:
        StudyError: no such file or shipped spec, a file that is not UTF-8 or cannot be read, a
            TOML syntax error, nesting too deep to parse, or an invalid spec.
    """
    path = Path(name_or_path)
    if path.is_file():
        source, folder = str(path), path.resolve().parent
        try:
            text = read_bytes_limited(path, source).decode("utf-8-sig")  # a byte-order mark some editors write
        except OSError as exc:
            raise StudyError(f"{source}: cannot read the study file: {exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise StudyError(f"{source}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    else:
        name = str(name_or_path)
        stem = name[:-5] if name.endswith(".toml") else name
        if "/" in stem or stem not in shipped_specs():
            raise StudyError(f"{name}: no such study file, and not a shipped study "
                             f"(shipped: {', '.join(shipped_specs())})")
        text = resources.files("quadopt.studies").joinpath(f"{stem}.toml").read_text(encoding="utf-8")
        source, folder = f"studies/{stem}.toml", None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise StudyError(f"{source}: nested too deeply to parse (thousands of levels); no valid spec nests "
                         "like that") from None
    return spec_from_mapping(data, source=source, source_dir=folder, check_problems=check_problems,
                             max_runs=max_runs)
