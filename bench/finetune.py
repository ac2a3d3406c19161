"""Frozen-trunk fine-tuning: the trunk cache against a plain open_clip loop over the same data.

Both runs fine-tune the same randomly initialised colman-clip-s (21M parameters, 224 px) on the same collected
frames for 20 epochs with the same freeze, seed and batch order; the plain loop (``--no-cache``) runs every step
through the whole model, as an open_clip training loop does with frozen parameters. Reported: wall time of the
whole job (trunk cache included), the speed-up, and the final losses (they must agree: same function).
Short: a few hundred 224x224 frames collected first on the embedded simulator.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import Bench  # noqa: E402
from colman.config.collect import CollectConfig  # noqa: E402
from colman.config.finetune import FinetuneConfig  # noqa: E402
from colman.config.sim import SimConfig  # noqa: E402
from colman.data.collect import collect_dataset  # noqa: E402
from colman.finetune.clip import finetune_clip  # noqa: E402
from colman.tracking.run import open_run  # noqa: E402

EPOCHS = int(os.environ.get("COLMAN_BENCH_EPOCHS", "20"))
MODEL = os.environ.get("COLMAN_BENCH_MODEL", "colman-clip-s")


def main() -> None:
    b = Bench("finetune")
    tmp = Path(tempfile.mkdtemp(prefix="colman-bench-finetune-"))
    try:
        data = tmp / "data"
        cc = CollectConfig(scenes="FloorPlan201,FloorPlan202,FloorPlan203,FloorPlan204", positions_per_scene=8, serial=True, progress=False)  # fmt: skip
        collect_dataset(cc, SimConfig(), seed=1, out=data, log=lambda s: None)
        out: dict[str, dict] = {}
        for freeze in ("all-but-last", "4"):
            for mode, cache in (("cached", True), ("plain", False)):
                cfg = FinetuneConfig(dataset=str(data), model=MODEL, freeze=freeze, cache=cache, epochs=EPOCHS, lr=1e-3)
                with open_run("finetune-clip", {"finetune": cfg}, runs_dir=tmp / "runs", tensorboard=False) as run:
                    t0 = time.perf_counter()
                    res = finetune_clip(cfg, run, seed=1, log=lambda s: None)
                    out[f"{freeze}.{mode}"] = {"s": time.perf_counter() - t0, "m": res.metrics}
            key = "all_but_last" if freeze == "all-but-last" else f"freeze{freeze}"
            c, p = out[f"{freeze}.cached"], out[f"{freeze}.plain"]
            b.compare(f"{key}.speedup", p["s"] / c["s"], 1.0, "x", cached_s=c["s"], plain_s=p["s"])
            b.report(f"{key}.cached_s", c["s"], "s")
            b.report(f"{key}.plain_s", p["s"], "s")
            b.report(f"{key}.cache_build_s", c["m"]["timing"]["cache_s"], "s")
            lc, lp = c["m"]["history"][-1]["train/loss"], p["m"]["history"][-1]["train/loss"]
            b.compare(f"{key}.final_train_loss", lc, lp, "nats")
            b.report(f"{key}.final_loss_abs_diff", abs(lc - lp), "nats")
            b.report(f"{key}.test_map_cached", c["m"]["test"]["map"], "mAP")
        b.report("train_frames", out["all-but-last.cached"]["m"]["data"]["frames"]["train"], "frames")
        b.report("epochs", EPOCHS, "epochs")
        b.report("load_average_1min", os.getloadavg()[0], "runnable")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(b.save())


if __name__ == "__main__":
    main()
