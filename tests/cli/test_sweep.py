"""``convoy sweep`` end to end: real processes, a real local Ray instance and a real Ray cluster on loopback."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT, convoy_argv, free_port, run_convoy, wait_until

RAY = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")


def _processes() -> dict[int, tuple[int, str]]:
    """Every process on this (Linux) machine: pid -> (parent pid, command line)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        found[int(entry.name)] = (parent, cmd)
    return found


def _cluster_pids(temp: str) -> set[int]:
    """The processes of the Ray cluster whose ``--temp-dir`` is ``temp``, and their children (the
    agents and workers rename themselves, so only their parents name the directory)."""
    procs = _processes()
    mine, pid = set(), os.getpid()
    while pid > 1 and pid in procs:  # never this test or its ancestors
        mine.add(pid)
        pid = procs[pid][0]
    pids = {pid for pid, (_, cmd) in procs.items() if temp in cmd} - mine
    while more := {pid for pid, (parent, _) in procs.items() if parent in pids} - pids - mine:
        pids |= more
    return pids


def _stop_ray_cluster(temp: str, grace_s: float = 15.0) -> None:
    """Stop the cluster this test started, and only it: ``ray stop`` would kill every Ray process
    on the machine, a sweep the user is running beside the tests included."""
    pids = _cluster_pids(temp)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, sig)
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and (pids := pids & _live(pids)):
            time.sleep(0.2)


def _live(pids: set[int]) -> set[int]:
    """Those of ``pids`` still running (not gone, not zombies)."""
    live = set()
    for pid in pids:
        with contextlib.suppress(OSError):
            if "\nState:\tZ" not in Path(f"/proc/{pid}/status").read_text():
                live.add(pid)
    return live


def _records(out: Path) -> list[dict]:
    path = out / "cells.jsonl"
    return [json.loads(x) for x in path.read_text().splitlines()] if path.is_file() else []


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ("simulation.watr=IB", "grid simulation.watr=IB: "),
        ("simulation.water=IB,QQ", "simulation.water must be one of"),
        ("simulation.water", "--grid 'simulation.water': expected KEY=V1,V2"),
    ],
)
def test_a_bad_grid_key_or_value_is_one_line_and_exit_2(tmp_path: Path, grid: str, message: str) -> None:
    out = run_convoy("sweep", "--topology", "topology/demo.toml", "--grid", grid, "--out", str(tmp_path / "s"))
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("convoy sweep: ") and message in lines[0], out.stderr
    assert not (tmp_path / "s").exists()


def test_a_cell_that_raises_is_reported_and_the_others_go_on(tmp_path: Path) -> None:
    grid = "robots.detector.weights=weights/wide_yolo.pt,/nonexistent/x.pt"  # the robots' detector, and none
    args = ("sweep", "--serial", "--topology", "topology/demo.toml", "--grid", grid, "--duration", "2")
    out = run_convoy(*args, "--out", str(tmp_path), "--format", "json", timeout=180)
    assert out.returncode == 1, out.stderr
    result = json.loads(out.stdout)
    assert result["summary"]["failed"] == 1 and result["summary"]["held"] == 1
    failed = next(r for r in _records(tmp_path) if r["status"] == "failed")
    assert "/nonexistent/x.pt" in failed["error"] and "WeightsError" in failed["error"]
    # --report on a grid with one more value: the two finished cells are tabulated, the third not run
    more = ("sweep", "--serial", "--topology", "topology/demo.toml", "--grid", grid + ",/nonexistent/y.pt")
    out = run_convoy(*more, "--duration", "2", "--out", str(tmp_path), "--report", "--format", "json", timeout=120)
    assert out.returncode == 1, out.stderr  # the failed cell is among those reported
    assert "3 cells, 2 done, reporting those; 1 not run" in out.stderr
    result = json.loads(out.stdout)
    assert result["summary"]["cells"] == 2 and result["summary"]["planned"] == 3 and result["summary"]["ran"] == 0
    assert len(result["cells"]) == 2 and len(_records(tmp_path)) == 2  # nothing ran, nothing appended
    # The first command again: the failed cell runs again (and fails again), the held one does not.
    out = run_convoy(*args, "--out", str(tmp_path), "--format", "json", timeout=180)
    assert out.returncode == 1, out.stderr
    assert "2 cells, 1 already done, 1 to run (1 failed before: run again)" in out.stderr
    assert json.loads(out.stdout)["summary"]["ran"] == 1 and len(_records(tmp_path)) == 3


def test_report_any_code_tabulates_an_archived_map_and_counts_what_other_code_made(tmp_path: Path) -> None:
    args = ("sweep", "--serial", "--topology", "topology/demo.toml", "--grid", "simulation.water=IB", "--duration", "2")
    out = run_convoy(*args, "--out", str(tmp_path), "--format", "json", timeout=180)
    assert out.returncode == 0, out.stderr
    # As if the code had changed since: the record's fingerprint is no longer the cell's.
    (record,) = _records(tmp_path)
    (tmp_path / "cells.jsonl").write_text(json.dumps({**record, "fingerprint": "0" * 16}) + "\n")
    out = run_convoy(*args, "--out", str(tmp_path), "--report", "--format", "json", timeout=120)
    assert out.returncode == 0, out.stderr
    assert "1 cells, 0 done, reporting those; 1 not run (1 done before by other code" in out.stderr
    assert json.loads(out.stdout)["summary"]["cells"] == 0
    out = run_convoy(*args, "--out", str(tmp_path), "--report", "--any-code", "--format", "json", timeout=120)
    assert out.returncode == 0, out.stderr
    assert "1 cells, 1 done, reporting those; 0 not run (1 of them made by other code" in out.stderr
    summary = json.loads(out.stdout)["summary"]
    assert summary["cells"] == 1 and summary["held"] == 1 and summary["other_code"] == 1 and summary["ran"] == 0
    assert len(_records(tmp_path)) == 1  # nothing ran
    out = run_convoy(*args, "--out", str(tmp_path), "--any-code")
    assert out.returncode == 2 and "--any-code goes with --report" in out.stderr, out.stderr


def test_the_quick_map_on_local_ray_resumes_after_a_kill(tmp_path: Path) -> None:
    """The quick variant of the robustness map: killed after its first cell, the same command runs
    only the cells that are missing, then the table, summary and heatmap are written. Every cell
    holds: the default suite's closed-loop check of the shipped detector (two waters, two looks)."""
    argv = convoy_argv("sweep", "--plan", "sweeps/quick.toml", "--out", str(tmp_path), "--format", "json")
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        wait_until(lambda: len(_records(tmp_path)) >= 1, 300, "the first cell")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
    first = _records(tmp_path)
    assert 1 <= len(first) < 4
    time.sleep(1.0)  # the killed Ray instance's workers are gone with their session
    out = run_convoy(*argv[3:], timeout=400)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["summary"]["ran"] == 4 - len(first) and result["summary"]["cells"] == 4
    assert result["summary"]["address"] == "local" and result["summary"]["cpus"] >= 1
    records = _records(tmp_path)
    assert len(records) == 4 and records[: len(first)] == first  # done cells kept as they were
    assert all(r["status"] == "ok" and r["held"] for r in records), [r.get("reasons") for r in records]
    assert (tmp_path / "table.md").is_file() and (tmp_path / "summary.json").is_file()
    assert (tmp_path / "heatmap-simulation.water-robots.body.appearance.png").stat().st_size > 10_000


@pytest.mark.skipif(RAY is None, reason="the ray CLI is not installed")
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="finds the cluster's processes in /proc")
def test_a_two_cell_sweep_on_a_ray_cluster_started_with_ray_start(tmp_path: Path) -> None:
    port = free_port()
    temp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # Ray's socket paths must stay under 107 bytes
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    head = [
        RAY,
        "start",
        "--head",
        "--node-ip-address=127.0.0.1",
        f"--port={port}",
        "--num-cpus=2",
        "--include-dashboard=false",
        f"--temp-dir={temp}",
        "--disable-usage-stats",
    ]
    started = subprocess.run(head, capture_output=True, text=True, timeout=120, env=env)
    assert started.returncode == 0, started.stderr[-2000:]
    try:
        out = run_convoy(
            "sweep",
            "--topology",
            "topology/demo.toml",
            "--grid",
            "simulation.water=IB,5C",
            "--duration",
            "3",
            "--address",
            f"127.0.0.1:{port}",
            "--out",
            str(tmp_path / "s"),
            "--format",
            "json",
            timeout=300,
        )
        assert out.returncode == 0, out.stderr
        result = json.loads(out.stdout)
        assert result["summary"]["address"] == f"127.0.0.1:{port}" and result["summary"]["ran"] == 2
        assert {r["status"] for r in result["cells"]} == {"held"}
    finally:
        _stop_ray_cluster(temp)
        left = _live(_cluster_pids(temp))
        shutil.rmtree(temp, ignore_errors=True)
    assert not left, f"the cluster's processes outlived the stop: {sorted(left)}"
