"""The likelihood ``convoy bench tracker --fit`` maximises is the filterpy filter's."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from convoy.bench.tracker_fit import Sequences, fit, log_likelihood
from convoy.perception.filters import BoxFilter, measurement
from convoy.perception.settings import TrackerSettings
from convoy.perception.tracker import model_of
from convoy.types import Box
from tests.conftest import ROOT, run_convoy


def _walk(seed: int, n: int = 90) -> dict[int, Box]:
    rng = random.Random(seed)
    cx, cy, w, h, out = 0.4, 0.5, 0.2, 0.15, {}
    for f in range(n):
        cx += rng.gauss(0, 0.005)
        cy += rng.gauss(0, 0.005)
        w *= math.exp(rng.gauss(0, 0.01))
        h *= math.exp(rng.gauss(0, 0.01))
        out[f] = Box(cx, cy, w, h)
    return out


@pytest.mark.parametrize("set_point", [None, Box(0.5, 0.5, 0.2, 0.2)])
def test_the_batched_likelihood_is_the_filterpy_filters(set_point: Box | None) -> None:
    s = TrackerSettings()
    seqs = [_walk(1), _walk(2)]
    jump = 1e-12  # every detection continues its track
    nll, _, n = log_likelihood(s, Sequences.of(seqs, 30.0), set_point, jump)
    total = 0.0
    target = None if set_point is None else np.array([0.5, 0.5, 0.5 * math.log(set_point.area)])
    for seq in seqs:
        frames = sorted(seq)
        b = seq[frames[0]]
        f = BoxFilter(model_of(s), measurement(b.cx, b.cy, b.w, b.h), target)
        for k in frames[1:]:
            b = seq[k]
            f.predict(1 / 30)
            y, S = f.innovation(measurement(b.cx, b.cy, b.w, b.h))
            total += 0.5 * (math.log(np.linalg.det(2 * math.pi * S)) + float(y @ np.linalg.solve(S, y)))
            f.update(measurement(b.cx, b.cy, b.w, b.h))
    assert n == sum(len(q) - 1 for q in seqs)
    # The fit scores c = (cx, cy, s, a) = M⁻¹ z, whose density is |det M| = 2 times that of z.
    assert nll == pytest.approx(total / n - math.log(2.0), abs=1e-6)


def test_a_fit_lowers_the_negative_log_likelihood() -> None:
    seqs = Sequences.of([_walk(k) for k in range(3)], 30.0)
    start = TrackerSettings()
    before = log_likelihood(start, seqs, None, 0.04)[0]
    best, jump, info = fit(start, seqs, None, keys=("pos_level_std", "scale_level_std"), max_evals=40)
    assert info["nll"] < before and 0 < jump < 1
    assert best.pos_vel_std == start.pos_vel_std, "only the keys asked for move"


@pytest.mark.skipif(not (ROOT.parent / "shared/data/diver-trajectories/train").is_dir(), reason="shared data absent")
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--fit", "--fit-keys", "pos_level_std,bogus"), "--fit-keys must name some of pos_level_std"),
        (("--fit", "--jump-prob", "1.5"), "--jump-prob must be in (0, 1)"),
        (("--set", "scale_vel_tau_s=0"), "scale_vel_tau_s must be > 0"),
    ],
)
def test_bad_fit_arguments_are_one_line_and_exit_2(args: tuple[str, ...], message: str) -> None:
    out = run_convoy("bench", "tracker", *args)
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], out.stderr
