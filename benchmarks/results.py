"""Shared helpers for the benchmark scripts: timing medians and the results file.

Each benchmark prints a markdown table and appends it, with the date, the machine and the
command that produced it, to ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def median_time(fn: Callable[[], object], *, repeat: int = 5, warmup: int = 1) -> float:
    """Median wall time [s] of ``fn()`` over ``repeat`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub-markdown table from a header and rows (values formatted with ``str``)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def machine() -> str:
    """One line describing this machine (CPU count, Python, platform)."""
    return (f"{platform.machine()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, {platform.system()}")


def append_results(title: str, body: str) -> None:
    """Append one section (title, date, machine, command, body) to ``RESULTS.md``."""
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    cmd = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    section = (f"\n## {title}\n\n{stamp} · {machine()} · `{cmd}`\n\n{body}\n")
    new = not RESULTS.exists()
    with RESULTS.open("a", encoding="utf-8") as fh:
        if new:
            fh.write("# Benchmark results\n\nAppended by the scripts here; newest last.\n")
        fh.write(section)
