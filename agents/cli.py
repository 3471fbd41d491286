"""The ``vsenvs`` command line.

Subcommands:

* ``vsenvs list``: the registered environments and the analytic baselines, one line each.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]


def _first_line(text: str | None) -> str:
    for line in (text or "").strip().splitlines():
        if line.strip():
            return line.strip()
    return ""


def cmd_list(args: argparse.Namespace) -> int:
    """Print the registered environment ids and the baseline names, with a one-line description each."""
    import gymnasium as gym

    import baselines
    import vsenvs

    print("Environments:")
    for env_id in vsenvs.ENV_IDS:
        spec = gym.spec(env_id)
        entry = spec.entry_point
        doc = ""
        if not isinstance(entry, str):
            doc = _first_line(entry.__doc__)
        else:
            module_name, _, cls_name = entry.partition(":")
            module = __import__(module_name, fromlist=[cls_name])
            doc = _first_line(getattr(module, cls_name).__doc__)
        print(f"  {env_id:<32} {doc}")
    print("Baselines:")
    for name in baselines.BASELINES:
        print(f"  {name:<32} {baselines.describe(name)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``vsenvs`` command (one sub-parser per subcommand)."""
    parser = argparse.ArgumentParser(
        prog="vsenvs",
        description="Active-perception environments, analytic baselines, training and evaluation reports.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p_list = sub.add_parser("list", help="list the registered environments and baselines")
    p_list.set_defaults(func=cmd_list)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vsenvs`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
