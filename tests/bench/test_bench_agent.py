"""``convoy bench agent``: the agent step's stages timed on rendered frames with jittered stamps."""

from __future__ import annotations

import json
import math

from tests.conftest import run_convoy

KEYS = {"detector", "backend", "image", "steps", "step_p50_ms", "step_p99_ms"} | {
    f"{s}_p{q}_ms" for s in ("decode", "detect", "track", "servo") for q in (50, 99)
}


def test_the_bench_times_every_stage_with_a_real_cameras_jittered_stamps() -> None:
    out = run_convoy(
        "bench", "agent", "--format", "json", "--detector", "none", "--frames", "4", "--steps", "30", "--warmup", "3",
        timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert set(r) == KEYS and r["steps"] == 30 and r["detector"] == "none"
    assert all(math.isfinite(r[k]) and r[k] >= 0 for k in KEYS if k.endswith("_ms"))
    assert r["track_p50_ms"] > 0 and r["step_p99_ms"] >= r["step_p50_ms"]


def test_a_jitter_beyond_half_the_period_is_one_line_and_exit_2() -> None:
    out = run_convoy("bench", "agent", "--detector", "none", "--jitter-ms", "40", timeout=60)
    assert out.returncode == 2 and "--jitter-ms must be in [0, 33.3333)" in out.stderr, out.stderr
