"""The FIFO read colman uses for AI2-THOR (``thor_server.WatchfulFifoServer``) against ai2thor's own, same run.

colman's read polls the Unity process every ``POLL_S`` while it waits, and stops at end-of-file; this measures
what that costs where it matters, reading frames: messages of one 300 x 300 RGB frame (ai2thor's default render
size) through an OS pipe, a writer thread feeding them, each implementation reading the same number. colman's
read also joins the pipe's chunks once where ai2thor's appends each to a growing bytes object (a copy per 64 KB
chunk), which shows at frame sizes; against a Unity step of milliseconds either read is small.

    python bench/thor_fifo.py            # a few seconds
"""

from __future__ import annotations

import os
import struct
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import Bench  # noqa: E402

FRAME = 300 * 300 * 3
MESSAGES = 400


def read_rate(server_class: type) -> float:
    """Frames per second read by ``server_class._read_with_timeout`` (header, then body, as ``_recv_message``)."""
    server = server_class(width=300, height=300, timeout=100.0)
    r, w = os.pipe()
    body = b"\x07" * FRAME
    message = struct.pack("!BI", 4, FRAME) + body

    def write() -> None:
        with os.fdopen(w, "wb") as f:
            for _ in range(MESSAGES):
                f.write(message)

    with os.fdopen(r, "rb") as pipe:
        writer = threading.Thread(target=write)
        t0 = time.perf_counter()
        writer.start()
        for _ in range(MESSAGES):
            header = server._read_with_timeout(pipe, 5, 100.0)
            size = struct.unpack("!BI", header)[1]
            assert len(server._read_with_timeout(pipe, size, 100.0)) == FRAME
        seconds = time.perf_counter() - t0
        writer.join()
    server.tmp_dir.cleanup()
    return MESSAGES / seconds


def main() -> None:
    from ai2thor.fifo_server import FifoServer

    from colman.sim.thor_server import watchful_server_class

    bench = Bench("thor_fifo")
    ours, theirs = [], []
    for _ in range(3):  # interleaved, best of three each
        ours.append(read_rate(watchful_server_class()))
        theirs.append(read_rate(FifoServer))
    bench.compare("read_frames_per_s", max(ours), max(theirs), "frames/s", frame_bytes=FRAME, messages=MESSAGES)
    bench.save()


if __name__ == "__main__":
    main()
