"""Bad network flags are one line and exit 2 (issue 14): lease and keep-alive given through --cfg,
a truncated Zenoh config file, an id of 10,000 characters."""

from __future__ import annotations

import pytest

from tests.conftest import ROOT, run_convoy

AGENT = ["agent", "--config", str(ROOT / "robots" / "aqua-1.toml"), "--perception", "off", "--fleet", "x"]


@pytest.mark.parametrize(
    "flags, expected",
    [
        (
            ["--cfg", "transport/link/tx/lease:-5"],
            "--cfg transport/link/tx/lease: must be an integer in [100, 60000], got '-5'",
        ),
        (["--cfg", "transport/link/tx/lease:0"], "must be an integer in [100, 60000], got '0'"),
        (["--cfg", 'transport/link/tx/lease:"soon"'], "got '\"soon\"'"),
        (
            ["--cfg", "transport/link/tx/keep_alive:0"],
            "--cfg transport/link/tx/keep_alive: must be an integer in [1, 100]",
        ),
        (["--debounce-ms", "-1"], "--debounce-ms must be in [0, 60000], got -1"),
    ],
)
def test_lease_keep_alive_and_debounce_are_validated(flags: list[str], expected: str) -> None:
    out = run_convoy(*AGENT, *flags, timeout=30)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and expected in lines[0], out.stderr


def test_a_truncated_zenoh_config_is_one_line(tmp_path) -> None:
    path = tmp_path / "robot.json5"
    path.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:7')
    out = run_convoy(*AGENT, "--zenoh-config", str(path), timeout=30)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert f"--zenoh-config {path}: not a valid Zenoh config: line 1, column" in lines[0], lines[0]


def test_a_10000_character_id_is_not_echoed_in_full(tmp_path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(f'id = "{"x" * 10_000}"\nrank = 1\n')
    out = run_convoy("agent", "--config", str(path), "--perception", "off", "--fleet", "x", timeout=30)
    assert out.returncode == 2 and len(out.stderr) < 500, out.stderr[:600]
    out = run_convoy("shore", "--fleet", "y" * 10_000, "--once", timeout=30)
    assert out.returncode == 2 and len(out.stderr) < 500, out.stderr[:600]
