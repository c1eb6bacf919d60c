"""`wmrtrack config show`: the effective configuration (defaults, file, overrides) as TOML."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import tomli_w

from wmrtrack.app.config import add_config_arguments, config_as_dict, load_config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="show the effective configuration")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    show = verbs.add_parser("show", help="print the configuration as TOML (loadable with --config)")
    add_config_arguments(show)
    show.set_defaults(func=run)


def _toml_ready(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _toml_ready(x) for k, x in v.items() if x is not None}  # TOML has no null
    if isinstance(v, tuple | list):
        return [_toml_ready(x) for x in v]
    return v


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config, args.overrides)
    sys.stdout.write(tomli_w.dumps(_toml_ready(config_as_dict(cfg))))
    return 0
