"""Shared by the benchmark scripts: keep one section per benchmark in reports/benchmarks.md."""

from __future__ import annotations

import sys
from pathlib import Path


def replace_section(path: str | Path, title: str, command: str, body: str) -> None:
    """Write ``## title`` with the command that made it, replacing an older copy of the section."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    section = f"## {title}\n\nCommand: `{command}`\n\n{body}\n"
    old = path.read_text() if path.exists() else "# Benchmarks\n\nEvery number below was printed by the command above it.\n"
    start = old.find(f"## {title}\n")
    if start >= 0:
        end = old.find("\n## ", start + 1)
        old = old[:start] + (old[end + 1 :] if end >= 0 else "")
    path.write_text(old.rstrip() + "\n\n" + section)


def publish(text: str, write: str | None, title: str, script: str) -> None:
    """Print a benchmark's section and, with ``--write PATH``, put it in PATH under ``## title``,
    with the command line that made it (this process's arguments)."""
    print(text)
    if write:
        replace_section(write, title, " ".join(["python", f"benchmarks/{script}", *sys.argv[1:]]), text)
