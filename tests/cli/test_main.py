"""The `convoy` command line: every subcommand answers --help, imports only what it needs, and turns
bad usage into one line and exit code 2 (end-to-end, through real processes)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from convoy.cli.main import COMMANDS
from tests.conftest import ROOT, run_convoy

HEAVY = ("torch", "cv2", "onnxruntime", "zenoh")


def imported_after(code: str) -> list[str]:
    probe = f"import sys\n{code}\nprint([m for m in {HEAVY!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().replace("'", '"'))


def test_top_level_help_lists_every_command_and_imports_nothing_heavy() -> None:
    out = run_convoy("--help")
    assert out.returncode == 0
    assert all(name in out.stdout for name in COMMANDS)
    assert imported_after("from convoy.cli.main import build_parser; build_parser()") == []


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_answers_help(command: str) -> None:
    out = run_convoy(command, "--help")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: convoy {command}")


@pytest.mark.parametrize(
    ("command", "allowed"),
    [
        ("shore", ()),
        ("agent", ("zenoh",)),  # the detector (and torch or onnxruntime) loads only in `run`
        ("launch", ()),
        ("router", ()),
        ("fleet", ()),
        ("faultproxy", ()),
    ],
)
def test_light_commands_do_not_import_heavy_libraries(command: str, allowed: tuple[str, ...]) -> None:
    loaded = imported_after(f"from convoy.cli.main import build_parser; build_parser({command!r})")
    assert set(loaded) <= set(allowed), f"convoy {command} imports {loaded} before it runs"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("sim", "--topology", "nowhere.toml"), "nowhere.toml: no such file"),
        (("sim", "--topology", "topology/demo.toml", "--duration", "-1"), "--duration must be > 0, got -1.0"),
        (("sim", "--topology", "topology/demo.toml", "--set", "simulation.water=X"), "simulation.water must be one of"),
        (("sim", "--topology", "topology/demo.toml", "--report-every", "0.5"), "--report-every must be ≥ 1"),
        (("sim", "--topology", "topology/demo.toml", "--trace", "no/such/dir/t.jsonl"), "--trace: cannot write"),
        (("sim", "--topology", "topology/demo.toml", "--workers", "-1"), "--workers must be ≥ 0, got -1"),
        (("world", "--topology", "topology/demo.toml", "--rate", "0"), "--rate must be > 0, got 0.0"),
        (
            ("agent", "--config", "robots/aqua-1.toml", "--set", "servo.desired_area=3"),
            "servo.desired_area must be ≤ 1",
        ),
        (("agent", "--config", "robots/aqua-1.toml", "--history-s", "0"), "--history-s must be in (0, 3600], got 0"),
        (("agent", "--config", "robots/aqua-1.toml", "--telemetry-hz", "-1"), "--telemetry-hz must be in [0, 1000]"),
        (("eval", "--detector", "reduced_yolo", "--data", "nowhere"), "nowhere"),
        (("bench", "render", "--frames", "0"), "--frames must be ≥ 1"),
    ],
)
def test_bad_usage_is_one_line_and_exit_2(args: tuple[str, ...], message: str) -> None:
    out = run_convoy(*args)
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"convoy {args[0]}") and message in lines[0], out.stderr


def test_sim_prints_the_per_follower_figures_as_json(tmp_path) -> None:
    trace = tmp_path / "trace.jsonl"
    out = run_convoy(
        "sim",
        "--topology",
        "topology/demo.toml",
        "--duration",
        "3",
        "--detector",
        "oracle",
        "--format",
        "json",
        "--report-every",
        "1",
        "--trace",
        str(trace),
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    records = [json.loads(line) for line in trace.read_text().splitlines()]
    assert len(records) == 2 * 45  # two followers, three seconds of a 15 Hz camera
    assert [(r["robot"], r["ahead"]) for r in records[:2]] == [("aqua-1", "aqua-0"), ("aqua-2", "aqua-1")]
    assert [r["t"] for r in records[::2]] == sorted(r["t"] for r in records[::2])
    followed = [r for r in records if r["truth"] is not None and r["track"] is not None]
    assert len(followed) > 80 and all(r["on"] == r["ahead"] and r["iou"] > 0.3 for r in followed)
    assert all(r["contrast"] >= 0.02 for r in records if r["truth"] is not None)  # the labelling floor
    assert result["detector"] == "oracle" and result["duration_s"] == pytest.approx(3.0)
    reports = [json.loads(line) for line in out.stderr.splitlines() if line.startswith("{")]
    assert [r["t"] for r in reports] == [1, 2]  # the figures so far, each simulated second
    assert [f["id"] for f in reports[-1]["followers"]] == ["aqua-1", "aqua-2"]
    assert [f["id"] for f in result["followers"]] == ["aqua-1", "aqua-2"]
    for f in result["followers"]:
        assert set(f) == {
            "id",
            "in_view",
            "max_gap_s",
            "mean_track_s",
            "tracks",
            "longest_track_s",
            "mean_distance_m",
            "min_distance_m",
            "area_error_rms",
        }
        assert f["in_view"] > 0.9  # three seconds in, the robot ahead is in view


@pytest.mark.parametrize(("given", "expected"), [(None, "1"), ("3", "3")])
def test_the_command_caps_openblas_at_one_thread_unless_the_user_chose(given: str | None, expected: str) -> None:
    """Before numpy loads: beside a busy core OpenBLAS's threads made the tracker's update 10× slower."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    code = "import convoy.cli.main, numpy, os; print(os.environ['OPENBLAS_NUM_THREADS'])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip() == expected, out.stderr
