"""Datasheets side by side, as the Markdown table of docs/characterize.md.

    python scripts/datasheet_table.py runs/paper-datasheet runs/paper_calibrated-datasheet ...

Each argument is a `gyro characterize` output folder (or its datasheet.json); the columns are
the datasheets in the order given, headed by their scenario's name; a row a datasheet lacks
is left empty.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def load(path: str) -> dict:
    p = Path(path)
    return json.loads((p / "datasheet.json" if p.is_dir() else p).read_text())


def cell(value) -> str:
    return "n/a" if value is None else f"{value:.4g}"


def table(docs: list[dict]) -> str:
    keys: dict[str, tuple[str, str]] = {}
    for doc in docs:
        for row in doc["rows"]:
            keys.setdefault(row["key"], (row["parameter"], row["unit"]))
    header = ["parameter", "unit"] + [f"`{d['scenario_name']}`" for d in docs]
    lines = ["| " + " | ".join(header) + " |", "|---|---|" + "---:|" * len(docs)]
    for key, (parameter, unit) in keys.items():
        values = [cell(d["metrics"][key]) if key in d["metrics"] else "" for d in docs]
        lines.append("| " + " | ".join([parameter, unit, *values]) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    sys.stdout.write(table([load(a) for a in sys.argv[1:]]))
