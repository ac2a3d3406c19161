"""``colman train`` with faults put into its hogwild workers, for tests/integration/test_train_faults.py.

    python tests/faulty_train.py [--crash-episode K [--crash-once FILE]] [--slow-start S] -- train ARGS...

It runs the console script's ``colman.cli.app.main`` (the same start-up as ``python -m colman.cli.app``) with the
hogwild pool's worker entry point patched in this process: the workers are spawned with :func:`faulty_worker_main`,
which patches the worker's own module in the child (where the fault has to happen) and then runs the real
:func:`colman.rl.strategies.hogwild.pool.worker_main`. colman itself has no test hook.

- ``--crash-episode K``: a worker exits abruptly (exit code 3) in the middle of episode K, after its first
  environment step; the reports it has already put are flushed first (as they would be by a worker that had run for
  a moment: a report still in the buffer of a worker that crashes is lost from the log, though its episode counts
  as trained). With ``--crash-once FILE`` only the first worker to create FILE crashes (a one-off crash);
- ``--slow-start S``: each worker sleeps S seconds after its process set-up, before it builds anything.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from typing import Any


def _crash_in_episode(worker: Any, env: Any, queue: Any, episode: int, once: str | None) -> None:
    step = env.step

    def crashing_step(actions: Any) -> Any:
        out = step(actions)
        if worker.slots[0].episode == episode:
            if once:
                try:
                    os.close(os.open(once, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    return out
            queue.close()
            queue.join_thread()
            os._exit(3)
        return out

    env.step = crashing_step


def faulty_worker_main(faults: dict[str, Any], *args: Any) -> None:
    """The hogwild worker's entry point (same arguments after ``faults``), with the faults patched in first."""
    from colman.rl.strategies.hogwild import pool

    if faults.get("slow_start"):
        setup = pool._child_setup

        def slow_setup(parent_pid: int) -> None:
            setup(parent_pid)
            time.sleep(faults["slow_start"])

        pool._child_setup = slow_setup
    if faults.get("crash_episode") is not None:
        queue, real = args[6], pool.make_worker

        def crashing_worker(*a: Any, **kw: Any) -> Any:
            worker = real(*a, **kw)
            env = worker.bank.envs[0]  # the worker's one environment, stepped in its process
            _crash_in_episode(worker, env, queue, faults["crash_episode"], faults.get("crash_once"))
            return worker

        pool.make_worker = crashing_worker
    pool.worker_main(*args)


def main() -> None:
    argv = sys.argv[1:]
    split = argv.index("--") if "--" in argv else len(argv)
    parser = argparse.ArgumentParser(prog="faulty_train.py")
    parser.add_argument("--crash-episode", type=int)
    parser.add_argument("--crash-once")
    parser.add_argument("--slow-start", type=float)
    ns = parser.parse_args(argv[:split])
    faults = {"crash_episode": ns.crash_episode, "crash_once": ns.crash_once, "slow_start": ns.slow_start}

    from colman import threads

    threads.pin_environment(1)  # as the console script does, before torch loads
    from colman.cli import app
    from colman.rl.strategies.hogwild import strategy

    strategy.worker_main = functools.partial(faulty_worker_main, faults)
    sys.argv = ["colman", *argv[split + 1 :]]
    app.main()


if __name__ == "__main__":
    main()
