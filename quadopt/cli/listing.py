"""``quadopt worlds``, ``quadopt planners``, ``quadopt trajectories``, ``quadopt controllers``: what is available."""

from __future__ import annotations

import argparse

from quadopt.cli._common import print_json
from quadopt.jsonable import to_jsonable


def register(sub: argparse._SubParsersAction) -> None:
    """Add the listing subcommands to the subparsers ``sub``."""
    p = sub.add_parser("worlds", help="list the shipped worlds")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_worlds)
    for group, name in (("planners", "planners"), ("trajectories", "trajectory generators"),
                        ("controllers", "controllers")):
        p = sub.add_parser(group, help=f"list the registered {name}")
        p.add_argument("--json", action="store_true", help="print JSON")
        p.set_defaults(func=_plugins, group=group)


def _worlds(args: argparse.Namespace) -> int:
    from quadopt.world import load_world, shipped_worlds

    rows = []
    for name in shipped_worlds():
        w = load_world(name)
        rows.append({"name": name, "extents": w.extents.tolist(), "n_blocks": w.n_blocks,
                     "start": w.start, "goal": w.goal,
                     "description": str(w.extra.get("description", ""))})
    if args.json:  # one object, as every --json output
        print_json({"worlds": rows})
    else:
        for r in rows:
            print(f"{r['name']:10s} {r['n_blocks']:3d} blocks  {r['description']}")
    return 0


def _plugins(args: argparse.Namespace) -> int:
    from quadopt import plugin

    group = {"planners": plugin.PLANNERS, "trajectories": plugin.TRAJECTORIES,
             "controllers": plugin.CONTROLLERS}[args.group]
    specs = plugin.specs(group)
    if args.json:
        print_json({args.group: [{"name": s.name, "description": s.description,
                                  "capabilities": sorted(s.capabilities),
                                  "params": [{"name": p.name, "default": p.default, "low": p.low, "high": p.high,
                                              "choices": list(p.choices), "description": p.description}
                                             for p in s.params]} for s in specs]})
    else:
        for s in specs:
            params = ", ".join(f"{p.name}={to_jsonable(p.default)}" for p in s.params)
            print(f"{s.name:22s} {s.description}" + (f"  [{params}]" if params else ""))
    return 0
