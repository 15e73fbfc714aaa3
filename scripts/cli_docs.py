"""Writes docs/cli/<command>.md from `hiroc <command> --help`, one page per command (tests check
the pages are current: run this after changing the CLI)."""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs" / "cli"


def commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    """(words, parser) for every command and subcommand, depth first."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                words = (*prefix, name)
                yield words, sub
                yield from commands(sub, words)


def help_text(parser: argparse.ArgumentParser) -> str:
    os.environ["COLUMNS"] = "100"  # the same wrapping wherever it runs
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        parser.print_help()
    return buf.getvalue()


def pages() -> dict[str, str]:
    from hiroc.cli import build_parser

    out = {}
    index = ["# Command line\n", "One page per command, generated from its `--help`.\n"]
    for words, sub in commands(build_parser()):
        title = "hiroc " + " ".join(words)
        name = f"{'_'.join(words)}.md"
        out[name] = f"# `{title}`\n\n```text\n{help_text(sub)}```\n"
        index.append(f"{'  ' * (len(words) - 1)}- [`{title}`]({name})")
    out["index.md"] = "\n".join(index) + "\n"
    return out


def main() -> int:
    DOCS.mkdir(parents=True, exist_ok=True)
    for name, text in pages().items():
        (DOCS / name).write_text(text)
    print(f"wrote {len(pages())} pages to {DOCS}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
