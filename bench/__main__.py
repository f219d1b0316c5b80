"""``python -m bench [NAME ...]``: run the benchmarks (all by default).

Every ``bench/bench_NAME.py`` module has ``run() -> str`` returning a Markdown
section, written into docs/benchmarks.md under NAME.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path

from bench.report import write_section


def available() -> list[str]:
    here = Path(__file__).parent
    return sorted(
        m.name[len("bench_") :]
        for m in pkgutil.iter_modules([str(here)])
        if m.name.startswith("bench_")
    )


def main(argv: list[str]) -> int:
    names = argv or available()
    unknown = sorted(set(names) - set(available()))
    if unknown:
        print(f"unknown benchmark(s) {unknown}; available: {available()}", file=sys.stderr)
        return 2
    for name in names:
        print(f"== bench {name}", flush=True)
        module = importlib.import_module(f"bench.bench_{name}")
        section = module.run()
        print(section, flush=True)
        write_section(name, section)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
