"""Writes one benchmark's section of BENCHMARKS.md, leaving the other sections as they are.

Each benchmark owns the text between `<!-- bench:NAME -->` and `<!-- /bench:NAME -->`;
the section starts with the machine, date and command so that every figure says where
it came from.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import os
import platform
import re
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "BENCHMARKS.md"
HEADER = "# Benchmarks\n\nFigures written by `make bench` (each section by its own script in `bench/`).\n"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return f"{cpu}, {os.cpu_count()} cores, {mem:.0f} GiB, Python {platform.python_version()}"


def median(xs) -> float:
    return float(statistics.median(xs))


def write_section(name: str, title: str, body: str, command: str | None = None) -> None:
    if command is None:
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        script = Path(sys.argv[0]).resolve()
        if spec is not None and spec.name:  # run as `python -m bench.NAME`, the form that always works
            shown = f"-m {spec.name}"
        else:
            shown = script.relative_to(ROOT).as_posix() if script.is_relative_to(ROOT) else sys.argv[0]
        command = " ".join(["python", shown, *sys.argv[1:]])
    stamp = _dt.date.today().isoformat()
    block = (
        f"<!-- bench:{name} -->\n## {title}\n\n"
        f"Machine: {machine()}. Date: {stamp}. Command: `{command}`.\n\n{body.strip()}\n"
        f"<!-- /bench:{name} -->"
    )
    with open(ROOT / ".benchmarks.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        text = BENCHMARKS.read_text() if BENCHMARKS.exists() else HEADER
        pattern = re.compile(rf"<!-- bench:{re.escape(name)} -->.*?<!-- /bench:{re.escape(name)} -->", re.S)
        text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block + "\n"
        tmp = BENCHMARKS.with_suffix(".md.tmp")
        tmp.write_text(text)
        tmp.replace(BENCHMARKS)
