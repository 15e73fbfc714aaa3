"""Writes docs/results/benchmarks.md from the benchmark records in docs/results/benchmarks/*.json
(what each script's `--json PATH` writes; see results.py).

    python benchmarks/kernels.py --json docs/results/benchmarks/kernels.json   # measure again
    python benchmarks/page.py                                                 # rewrite the page

`--check` exits 1, writing nothing, when the page differs from what the records give.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ROOT / "docs" / "results" / "benchmarks"
PAGE = ROOT / "docs" / "results" / "benchmarks.md"
ORDER = ("kernels", "sim", "env_throughput", "rollout", "rollout_overlap", "sft", "two_jobs")
# records written by hand from the numbers the README gave before this page existed
TRANSCRIBED = "transcribed from that day's README; ranges span the runs made then"

HEADER = """# Benchmarks

Written by `python benchmarks/page.py` from the records in [benchmarks/](benchmarks/), which the
scripts in `benchmarks/` write with `--json PATH`; edit the records, not this page. A speed claim
is a ratio against a reference measured in the same run, on the machine named with it. Timings
on the small, shared development machine vary from day to day, so numbers measured on different
days compare only roughly.

To measure again (each command replaces its record), then rewrite the page:

```bash
python benchmarks/kernels.py --json docs/results/benchmarks/kernels.json
python benchmarks/sim.py --json docs/results/benchmarks/sim.json
python benchmarks/env_throughput.py --json docs/results/benchmarks/env_throughput.json
python benchmarks/rollout.py --json docs/results/benchmarks/rollout_small.json
python benchmarks/rollout.py --preset paper --json docs/results/benchmarks/rollout_paper.json
python benchmarks/sft.py --json docs/results/benchmarks/sft.json
python benchmarks/page.py
```
"""


def table(columns: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    return out + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]


def section(records: list[dict]) -> list[str]:
    """One benchmark: its title, what it measures, one table (a "measured" column when several
    records share it), where and how each record was measured, and the records' notes."""
    first = records[0]
    out = [f"## {first['title']}", "", first["about"], ""]
    columns = first["table"]["columns"]
    if len(records) > 1 and all(r["table"]["columns"] == columns for r in records):
        rows = [[*row, r["date"]] for r in records for row in r["table"]["rows"]]
        out += table([*columns, "measured"], rows)
    else:
        for r in records:
            out += table(r["table"]["columns"], r["table"]["rows"]) + [""]
        out.pop()
    out.append("")
    for r in records:
        how = f"; {TRANSCRIBED}" if r.get("transcribed") else ""
        out.append(f"- {r['date']}: `{r['command']}` on {r['machine']}{how}.")
    for r in records:
        out += [f"- {note}" for note in r["notes"]]
    return out + [""]


def render() -> str:
    records = [json.loads(p.read_text()) for p in sorted(RECORDS.glob("*.json"))]
    unknown = {r["benchmark"] for r in records} - set(ORDER)
    if unknown:
        raise SystemExit(f"records of unknown benchmarks: {sorted(unknown)}")
    lines = [HEADER]
    for name in ORDER:
        mine = sorted((r for r in records if r["benchmark"] == name), key=lambda r: r["command"])
        if mine:
            lines += section(mine)
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only say whether the page is current")
    args = parser.parse_args()
    text = render()
    if args.check:
        if PAGE.read_text() != text:
            print(f"{PAGE} is out of date: run python benchmarks/page.py", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
