"""The shore CLI starts fast and never imports torch (it runs on a laptop on the boat)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT, convoy_argv


def test_shore_never_imports_torch() -> None:
    code = (
        "import sys; from convoy.cli.main import build_parser; build_parser('shore');"
        "import convoy.shore.station, convoy.shore.monitor, convoy.transport, convoy.wire, convoy.config;"
        "bad = [m for m in ('torch', 'onnxruntime', 'cv2') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.zenoh
def test_shore_once_on_an_empty_fleet_starts_and_answers_fast(fleet: str) -> None:
    t0 = time.monotonic()
    out = subprocess.run(convoy_argv("shore", "--fleet", fleet, "--once", "--format", "json", "--wait", "0"),
                         cwd=ROOT, capture_output=True, text=True, timeout=30)
    took = time.monotonic() - t0
    assert out.returncode == 0, out.stderr
    assert '"robots": []' in out.stdout
    assert took < 1.0, f"shore took {took:.2f} s to start, listen and answer"
