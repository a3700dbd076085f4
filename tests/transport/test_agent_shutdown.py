"""An agent stopped while its model is still loading leaves the fleet at once (issue 14)."""

from __future__ import annotations

import signal
import time

import pytest

from convoy.transport import NetworkOptions, open_session
from convoy.wire import keys
from tests.conftest import ROOT, Processes, wait_until

pytestmark = pytest.mark.zenoh


@pytest.mark.parametrize("after_s", [0.3, 1.0])
def test_sigterm_while_perception_loads_withdraws_the_token_at_once(
    procs: Processes, fleet: str, after_s: float
) -> None:
    import zenoh

    events: list[tuple[float, zenoh.SampleKind]] = []
    with open_session(NetworkOptions(fleet=fleet)) as s:
        sub = s.liveliness().declare_subscriber(
            keys.alive_all(fleet), lambda sample: events.append((time.monotonic(), sample.kind))
        )
        proc = procs.start("aqua-1", "agent", "--config", str(ROOT / "robots" / "aqua-1.toml"), "--fleet", fleet)
        wait_until(lambda: any(k == zenoh.SampleKind.PUT for _, k in events), 30.0, "aqua-1's token")
        time.sleep(after_s)  # the scenario: a stop request this long after the robot joined, model still loading
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        wait_until(lambda: any(k == zenoh.SampleKind.DELETE for _, k in events), 10.0, "aqua-1's token withdrawn")
        gone = next(t for t, k in events if k == zenoh.SampleKind.DELETE) - sent
        sub.undeclare()
    assert proc.wait(timeout=10) == 0, procs.log("aqua-1")
    print(f"token withdrawn {gone * 1e3:.0f} ms after SIGTERM sent {after_s} s after joining")
    assert gone < 0.5, f"the token went {gone:.2f} s after SIGTERM"
