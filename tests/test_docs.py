"""The repository's docs stand on their own: no comment, docstring or page points at files a
user of the package does not have (the project's shared notes, the paper's LaTeX source) or at
an issue tracker's numbers, and every relative link in the Markdown pages resolves."""

import re
import subprocess
from pathlib import Path

import pytest
from conftest import ROOT

CHECKED = ("python", "cpp", "bindings", "tests", "docs", "README.md", "notebooks", "benchmarks")
CHECKED += ("experiments", "scripts")
OUTSIDE = re.compile(
    r"\.\./shared|REFERENCE\.md|OBJECTS\.md|PANDA\.md|CONVENTIONS\.md|hiroc-paper\.tex|issue [0-9]"
)
LINK = re.compile(r"\]\(([^)\s]+)\)")


def tracked(*paths: str) -> list[Path]:
    """The files git tracks under `paths` (relative to the repository)."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: the tracked files are unknown")
    out = subprocess.run(
        ["git", "ls-files", "-z", "--", *paths], cwd=ROOT, capture_output=True, check=True
    ).stdout
    return [ROOT / name for name in out.decode().split("\0") if name]


def test_nothing_points_outside_the_repository():
    found = []
    for path in tracked(*CHECKED):
        text = path.read_bytes().decode("utf-8", errors="replace")
        for number, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not found, "point at docs/reference/ or a public source instead:\n" + "\n".join(found)


def test_relative_links_in_markdown_resolve():
    broken = []
    for page in tracked("README.md", "docs", "notebooks", "benchmarks"):
        if page.suffix != ".md":
            continue
        for target in LINK.findall(page.read_text()):
            if re.match(r"[a-z]+:|#", target):  # a web address or an anchor on the same page
                continue
            if not (page.parent / target.split("#")[0]).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, broken


API_NAME = re.compile(r"`(hiroc(?:\.[A-Za-z_][A-Za-z0-9_]*)+)")


def test_api_names_in_the_pages_exist():
    """Every `hiroc.x.y` a page names is a module or an attribute of one (`hiroc.x.Class.method`
    too): a rename that misses the docs fails here."""
    import importlib

    def exists(name: str) -> bool:
        parts = name.split(".")
        for n in range(len(parts), 0, -1):  # the longest importable prefix, then attributes
            try:
                obj = importlib.import_module(".".join(parts[:n]))
            except ImportError:
                continue
            return all((obj := getattr(obj, a, None)) is not None for a in parts[n:])
        return False

    missing = []
    for page in tracked("README.md", "docs"):
        if page.suffix != ".md" or "results" in page.parts:
            continue
        missing += [
            f"{page.relative_to(ROOT)}: {name}"
            for name in sorted(set(API_NAME.findall(page.read_text())))
            if not exists(name)
        ]
    assert missing == []
