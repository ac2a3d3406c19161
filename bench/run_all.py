"""Run every benchmark script in bench/ (``make bench``); each prints ``bench NAME: VALUE UNIT`` lines."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    # gpu_check.py is the GPU machine's check, a step at a time (scripts/gpu_check.sh), not a benchmark to run here
    skip = ("run_all.py", "gpu_check.py")
    scripts = sorted(p for p in HERE.glob("*.py") if not p.name.startswith("_") and p.name not in skip)
    only = set(sys.argv[1:])
    failed = []
    for script in scripts:
        if only and script.stem not in only:
            continue
        print(f"== {script.name}", flush=True)
        t0 = time.time()
        rc = subprocess.call([sys.executable, str(script)], cwd=HERE.parent)
        print(f"== {script.name}: exit {rc} in {time.time() - t0:.1f} s", flush=True)
        if rc != 0:
            failed.append(script.name)
    if failed:
        print(f"failed benchmarks: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
