#!/usr/bin/env python3
"""Reads a pact run's TensorBoard event files with TensorBoard's own reader and checks them
against the run's metrics.jsonl. Not part of CI (it needs the tensorboard package):

    python3 -m pip install tensorboard==2.20.0
    cargo run --release -- train --task press --steps 600 --run-dir /tmp/tb-run --force
    python3 tests/external/check_tensorboard.py /tmp/tb-run

Exits non-zero, naming the tag, when a scalar is missing or differs.
"""
import json
import math
import pathlib
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def flatten(prefix, value, out):
    if isinstance(value, bool):
        out[prefix] = float(value)
    elif isinstance(value, (int, float)):
        out[prefix] = float(value)
    elif isinstance(value, dict):
        for key, v in value.items():
            if key not in ("kind", "wall_time_s"):
                flatten(f"{prefix}/{key}", v, out)


def main(run):
    run = pathlib.Path(run)
    acc = EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    expected = {}
    step = 0
    for line in (run / "metrics.jsonl").read_text().splitlines():
        row = json.loads(line)
        # A row without env steps (the final evaluation) is logged at the step before it.
        step = row.get("env_steps", row.get("learner_steps", step))
        values = {}
        flatten(row["kind"], row, values)
        for tag, v in values.items():
            expected.setdefault(tag, []).append((step, v))
    checked = 0
    for tag, points in expected.items():
        if tag not in tags:
            sys.exit(f"tag {tag} is in metrics.jsonl but not in the event files")
        got = [(e.step, e.value) for e in acc.Scalars(tag)]
        if len(got) != len(points):
            sys.exit(f"tag {tag}: {len(got)} events, {len(points)} rows")
        for (s1, v1), (s2, v2) in zip(got, points):
            if s1 != s2 or not math.isclose(v1, v2, rel_tol=1e-6, abs_tol=1e-6):
                sys.exit(f"tag {tag}: event ({s1}, {v1}) against row ({s2}, {v2})")
            checked += 1
    print(f"{len(expected)} tags, {checked} scalars: TensorBoard reads what metrics.jsonl holds")


if __name__ == "__main__":
    main(sys.argv[1])
