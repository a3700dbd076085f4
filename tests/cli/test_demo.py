"""``convoy demo``: the world, three robots and the shore as real processes on this machine."""

from __future__ import annotations

import json

import pytest

from tests.conftest import run_convoy


@pytest.mark.zenoh
def test_with_the_dashboard_on_json_output_is_the_summary_alone_on_stdout() -> None:
    out = run_convoy("demo", "--duration", "6", "--format", "json", timeout=120)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)  # the whole of stdout: the live table went to stderr
    assert [f["id"] for f in summary["followers"]] == ["aqua-1", "aqua-2"]
    assert summary["exited"] == {}
    assert "aqua-0" in out.stderr  # the table was drawn
