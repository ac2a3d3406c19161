"""metrics.jsonl and TensorBoard after a killed job: a torn line does not eat the next row, and a resume rewinds
to its checkpoint (the later rows are moved, not lost, and TensorBoard hides them)."""

from __future__ import annotations

import json
from pathlib import Path

from colman.tracking.logger import MetricLogger, read_metrics


def _scalars(run_dir: Path, key: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"))
    acc.Reload()
    return [(e.step, round(e.value, 6)) for e in acc.Scalars(key)]


def test_a_torn_last_line_does_not_swallow_the_next_row(tmp_path):
    (tmp_path / "metrics.jsonl").write_text('{"step": 1, "train/x": 1.0}\n{"step": 2, "tr')  # killed mid-line
    log = MetricLogger(tmp_path, tensorboard=False)
    log.log(3, {"train/x": 3.0})
    log.close()
    assert [r["step"] for r in read_metrics(tmp_path)] == [1, 3]


def test_rewind_moves_later_rows_and_torn_lines_and_keeps_the_rest(tmp_path):
    log = MetricLogger(tmp_path, tensorboard=False)
    for step in range(1, 11):
        log.log(step, {"train/x": float(step)})
    log.close()
    with open(tmp_path / "metrics.jsonl", "a") as fh:
        fh.write('{"step": 11, "tra')  # the killed job's last, torn line
    log = MetricLogger(tmp_path, tensorboard=False)
    assert log.rewind(6) == 5  # steps 7-10 and the torn line
    log.log(7, {"train/x": 70.0})
    log.close()
    rows = list(read_metrics(tmp_path))
    assert [(r["step"], r["train/x"]) for r in rows] == [*((s, float(s)) for s in range(1, 7)), (7, 70.0)]
    moved = (tmp_path / "metrics.rewound.jsonl").read_text().splitlines()
    assert [json.loads(x)["step"] for x in moved[:4]] == [7, 8, 9, 10] and moved[4] == '{"step": 11, "tra'
    log = MetricLogger(tmp_path, tensorboard=False)
    assert log.rewind(7) == 0 and (tmp_path / "metrics.rewound.jsonl").read_text().splitlines() == moved  # idempotent
    log.close()


def test_rewind_hides_the_later_tensorboard_events(tmp_path):
    log = MetricLogger(tmp_path)
    for step in range(1, 11):
        log.log(step, {"train/x": float(step)})
    log.close()
    assert [s for s, _ in _scalars(tmp_path, "train/x")] == list(range(1, 11))
    log = MetricLogger(tmp_path)
    log.rewind(6)
    log.log(7, {"train/x": 70.0})
    log.log(8, {"train/x": 80.0})
    log.close()
    assert _scalars(tmp_path, "train/x") == [*((s, float(s)) for s in range(1, 7)), (7, 70.0), (8, 80.0)]
