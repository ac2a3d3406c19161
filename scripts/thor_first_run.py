"""First run on a real AI2-THOR build: start, FurnLift with the TV lifted, a small collection, a Unity crash.

    python scripts/thor_first_run.py                                  # the build in ~/.ai2thor, CloudRendering
    python scripts/thor_first_run.py --thor-build ~/builds/thor-CloudRendering-f0825767... --json first-run.json
    python scripts/thor_first_run.py --thor-platform x11 --thor-x-display :0

Prints one line per check (``check NAME: ok|FAIL (seconds) what it saw``) and, with --json, writes every number
to a report to send back. Exit status 0 when every check passed, 1 otherwise, 2 for bad options. See
docs/ai2thor.md, "First run on a real build", for what each check shows and what to do when one fails.
"""

from __future__ import annotations

import argparse
import sys

from colman.config import SimConfig
from colman.errors import ColmanError


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--thor-build", help="Unity executable or release folder (default: ai2thor's cache)")
    p.add_argument("--thor-commit", help="build commit in ~/.ai2thor (default: the one ai2thor pins)")
    p.add_argument("--thor-platform", default="cloudrendering", choices=("cloudrendering", "x11"))
    p.add_argument("--thor-x-display", help="X display for x11, such as :0")
    p.add_argument("--thor-start-timeout", type=float, default=60.0, help="seconds for Unity to start (default 60)")
    p.add_argument("--scene", default="FloorPlan201", help="the living room every check uses (default FloorPlan201)")
    p.add_argument("--size", type=int, default=84, help="frame size the agents get (default 84)")
    p.add_argument("--no-preflight", action="store_true", help="skip colman's platform checks (Vulkan, X display)")
    p.add_argument("--json", help="write the full report to this file")
    args = p.parse_args(argv)
    try:
        sim = SimConfig(
            backend="ai2thor",
            size=args.size,
            thor_build=args.thor_build,
            thor_commit=args.thor_commit,
            thor_platform=args.thor_platform,
            thor_x_display=args.thor_x_display,
            thor_start_timeout=args.thor_start_timeout,
        )
    except ColmanError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from colman.data.thor_check import run_checks
    from colman.tracking.atomic import atomic_write_json

    results = run_checks(sim, scene=args.scene, preflight=not args.no_preflight, say=lambda s: print(s, flush=True))
    failed = [r.name for r in results if not r.ok]
    print(
        f"{len(results) - len(failed)} of {len(results)} checks passed"
        + (f"; failed: {', '.join(failed)}" if failed else "")
    )
    if args.json:
        atomic_write_json(args.json, {"sim": sim.to_dict(),
                                      "checks": [vars(r) for r in results]})  # fmt: skip
        print(f"report: {args.json}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
