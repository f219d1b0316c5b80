"""``python -m bench.fuzz [EXAMPLES]``: the long fuzzing run (``make fuzz``).

The same schemathesis test as the test command (tests/service/test_fuzz.py,
against a real ``undistort serve`` on loopback) with ``EXAMPLES`` generated
cases per operation instead of a dozen (default 300: some minutes on two cores).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_EXAMPLES = 300


def main(argv: list[str]) -> int:
    examples = int(argv[0]) if argv else DEFAULT_EXAMPLES
    env = {**os.environ, "UNDISTORT_FUZZ_EXAMPLES": str(examples)}
    test = str(ROOT / "tests" / "service" / "test_fuzz.py")
    return subprocess.call([sys.executable, "-m", "pytest", "-q", test], cwd=ROOT, env=env)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
