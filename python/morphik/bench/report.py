"""The paper's numbers and the markdown our tables are written in (ours, the paper's in parentheses)."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Optional, Sequence

from .._files import PACKAGE_DIR

__all__ = ["paper_tables_path", "paper_tables", "PAPER_TABLES", "markdown_table", "cell", "display_command",
           "print_and_write"]


def paper_tables_path() -> Optional[Path]:
    """Where the paper's tables are read from: `$MORPHIK_PAPER_TABLES`, else the copy shipped with the package
    (`morphik/paper_tables.json`), else a checkout's `shared/paper/tables.json`; None: nowhere."""
    env = os.environ.get("MORPHIK_PAPER_TABLES")
    cands = [Path(env)] if env else []
    cands.append(PACKAGE_DIR / "paper_tables.json")
    cands += [p / "shared" / "paper" / "tables.json" for p in PACKAGE_DIR.parents]
    return next((c for c in cands if c.is_file()), None)


def paper_tables() -> dict:
    """The paper's numbers (see `paper_tables_path`); {} when none are found."""
    p = paper_tables_path()
    return json.loads(p.read_text()) if p else {}


PAPER_TABLES = paper_tables()


def cell(ours: float, paper: Optional[float], fmt: str) -> str:
    """`ours (paper)`, or `ours` when the paper has no number."""
    s = format(ours, fmt)
    return s + (f" ({format(paper, fmt)})" if paper is not None else "")


def markdown_table(head: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table with header `head`."""
    lines = ["| " + " | ".join(map(str, head)) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def display_command(script: str, argv: Sequence[str]) -> str:
    """The command line for a results file: absolute paths shortened to their file name (no machine paths)."""
    return " ".join(["python", script] + [os.path.basename(a) if os.path.isabs(a) else a for a in argv])


def print_and_write(text: str, path: Optional[str] = None) -> None:
    """Print a results table, and write it to `path` (a markdown file) when one is given."""
    text = text.rstrip("\n") + "\n"
    print(text, end="")
    if path:
        with open(path, "w") as f:
            f.write(text)
