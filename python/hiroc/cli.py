"""The `hiroc` command line: one function per subcommand; `hiroc --help` lists them."""

from __future__ import annotations

import argparse
import json
import platform
import sys
from collections.abc import Sequence


def _cmd_info(args: argparse.Namespace) -> int:
    """Print the package version, the C++ core's thread count and the PyTorch build."""
    import torch

    import hiroc

    info = {
        "hiroc": hiroc.__version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda_available": torch.cuda.is_available(),
        "core_threads": hiroc.get_num_threads(),
        "machine": platform.machine(),
    }
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        width = max(len(k) for k in info)
        for k, v in info.items():
            print(f"{k:<{width}}  {v}")
    return 0


def _cmd_tasks(args: argparse.Namespace) -> int:
    """List the LIBERO tasks: suite, id, episode limit, instruction and subgoal plan."""
    from hiroc.tasks import list_tasks

    specs = list_tasks(args.suite)
    if args.json:
        print(json.dumps([t.to_dict() for t in specs], indent=2))
        return 0
    for t in specs:
        print(f"{t.suite:<8} {t.task_id:>2}  max {t.max_steps:>3}  {t.language}")
        if args.subgoals:
            for i, s in enumerate(t.subgoals):
                print(f"{'':<17}{i + 1}. {s}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    import hiroc

    parser = argparse.ArgumentParser(
        prog="hiroc",
        description=(
            "HiRoC: hierarchical post-training of vision-language-action robot policies "
            "(a frozen planner writes subgoals, an executor is trained with hierarchical GRPO)."
        ),
        epilog="Run 'hiroc COMMAND --help' for the options of one command.",
    )
    parser.add_argument("--version", action="version", version=f"hiroc {hiroc.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "info", help="show versions and the C++ core's configuration", description=_cmd_info.__doc__
    )
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser(
        "tasks",
        help="list the 40 LIBERO tasks and their subgoal plans",
        description=_cmd_tasks.__doc__,
    )
    p.add_argument("--suite", help="spatial, object, goal or long (default: all four)")
    p.add_argument("--subgoals", action="store_true", help="also print each task's subgoal plan")
    p.add_argument("--json", action="store_true", help="print every field as JSON")
    p.set_defaults(func=_cmd_tasks)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as e:
        print(f"hiroc {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hiroc {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
