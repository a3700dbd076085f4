"""The single-target box trackers: contract behaviours, over every registered tracker where shared."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from filterpy.kalman import IMMEstimator, KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from convoy.perception.settings import TrackerSettings
from convoy.perception.tracker import TRACKERS, KalmanBoxTracker, create_tracker, focal_from_fov
from convoy.settings import ConfigError, build
from convoy.types import Box, Detection

SHARED = Path(__file__).resolve().parents[3] / "shared"
FOCAL = focal_from_fov(74.0, 4 / 3)  # the simulated Aqua's camera


def det(cx: float, cy: float = 0.5, w: float = 0.2, h: float = 0.1, conf: float = 0.9) -> Detection:
    return Detection(Box(cx, cy, w, h), conf)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_no_box_after_drop_after_s(name: str) -> None:
    s = TrackerSettings(name=name, drop_after_s=2.0)
    tr = create_tracker(s, focal=FOCAL)
    for k in range(15):
        assert tr.update([det(0.3 + 0.01 * k)], k / 15) is not None
    last = 14 / 15
    t = last
    while t < last + 4.0:
        t += 1 / 15
        track = tr.update([], t)
        pred = tr.predict(t)
        if t - last > 2.0:
            assert track is None and pred is None, (
                f"{name} still reports a box {t - last:.2f} s after the last detection"
            )
        else:
            assert track is not None and math.isclose(track.stale_s, t - last, abs_tol=1e-9)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_time_going_backwards_raises(name: str) -> None:
    tr = create_tracker(TrackerSettings(name=name), focal=FOCAL)
    tr.update([det(0.5)], 1.0)
    with pytest.raises(ValueError, match="backwards"):
        tr.update([det(0.5)], 0.5)


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_low_confidence_alone_does_not_start_a_track(name: str) -> None:
    tr = create_tracker(TrackerSettings(name=name), focal=FOCAL)
    assert tr.update([det(0.5, conf=0.3)], 0.0) is None
    assert tr.update([det(0.5, conf=0.6)], 0.1) is not None


def test_unknown_tracker_name_is_rejected_with_the_allowed_names() -> None:
    with pytest.raises(ValueError, match="tracker.name must be one of hold, kalman"):
        create_tracker(TrackerSettings(name="sort"), focal=FOCAL)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"low_confidence": 0.7, "high_confidence": 0.5}, "low_confidence must be ≤"),
        ({"drop_after_s": 0}, "drop_after_s must be > 0"),
        ({"gate_chi2": 30.0}, "gate_chi2 must be ≤"),
        ({"bogus": 1}, "unknown key"),
    ],
)
def test_settings_validation(table: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        build(TrackerSettings, table, source="robots/x.toml", prefix="tracker")


def test_the_filter_is_filterpy() -> None:
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    tr.update([det(0.5)], 0.0)
    assert isinstance(tr._filter.kf, KalmanFilter)


def test_sigma_grows_while_coasting_and_shrinks_on_redetection() -> None:
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    for k in range(30):
        tr.update([det(0.5 + 0.01 * math.sin(k))], k / 15)
    t_last = 29 / 15
    sigmas = [tr.update([], t_last + k / 15).sigma for k in range(1, 10)]
    assert all(b > a for a, b in zip(sigmas, sigmas[1:])), "uncertainty must grow while coasting"
    track = tr.update([det(0.5)], t_last + 10 / 15)
    assert track.stale_s == 0 and track.sigma < sigmas[-1]


def test_a_motion_is_extrapolated_briefly_then_stops() -> None:
    """A damped velocity: after a swing the prediction runs on a little, then stays (no set point)."""
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    for k in range(60):
        tr.update([det(0.5)], k / 30)
    for k in range(60, 66):
        tr.update([det(0.5 + 0.01 * (k - 59))], k / 30)  # swinging right at 0.3 widths/s
    now = tr.predict(65 / 30).box.cx
    later = [tr.predict(65 / 30 + dt).box.cx for dt in (0.5, 1.0, 1.9)]
    assert now - 1e-9 <= later[0] < now + 0.05, "it runs on less than the swing's last 0.2 s (0.06)"
    assert later[-1] == pytest.approx(later[1], abs=0.002), "then it stays, never extrapolated for ever"


def test_with_a_set_point_a_coasting_box_returns_towards_it() -> None:
    """The servo keeps its target at the set point: a box off it drifts back while the track coasts."""
    target = Box(0.5, 0.5, 0.2, 0.2)
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL, set_point=target)
    for k in range(60):
        tr.update([det(0.3, 0.5, 0.1, 0.1)], k / 30)
    now = tr.predict(59 / 30).box
    later = [tr.predict(59 / 30 + dt).box for dt in (0.5, 1.0, 1.9)]
    areas = [now.area] + [b.area for b in later]
    assert all(a < b for a, b in zip(areas, areas[1:])) and areas[-1] < target.area, "the size returns to it"
    assert now.cx - 1e-9 <= later[0].cx <= later[-1].cx < 0.5, "and the centre too, much more slowly"
    free = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)  # no set point: nothing pulls
    for k in range(60):
        free.update([det(0.3, 0.5, 0.1, 0.1)], k / 30)
    assert free.predict(59 / 30 + 1.9).box.area == pytest.approx(0.01, rel=0.01)


def test_real_time_step_not_frame_count() -> None:
    """The same motion sampled at 5 and at 30 Hz gives about the same prediction one second on."""
    preds = []
    for rate in (5, 30):
        tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
        for k in range(2 * rate + 1):
            t = k / rate
            tr.update([det(0.3 + (0.1 if t >= 1.0 else 0.0))], t)
        preds.append(tr.predict(3.0).box.cx)
    assert preds[0] == pytest.approx(preds[1], abs=0.01)
    assert 0.3 < preds[0] <= 0.4 + 1e-9


def test_nis_is_collected_and_mostly_within_the_95_percent_bound_on_matching_noise() -> None:
    """Detections drawn from the filter's own measurement noise about a still target: NIS ≈ χ²(4)."""
    s = TrackerSettings()
    tr = KalmanBoxTracker(s, focal=FOCAL, keep_nis=True)
    rng = random.Random(5)
    for k in range(600):
        w, h = 0.2, 0.1
        box = Box(
            0.5 + rng.gauss(0, s.meas_pos_std) * w,
            0.5 + rng.gauss(0, s.meas_pos_std) * h,
            w * math.exp(rng.gauss(0, s.meas_size_std)),
            h * math.exp(rng.gauss(0, s.meas_size_std)),
        )
        tr.update([Detection(box, 0.9)], k / 30)
    inside = sum(v <= 9.4877 for v in tr.nis) / len(tr.nis)
    assert len(tr.nis) == 599 and inside > 0.9


def test_the_imm_option_mixes_two_filterpy_filters_and_coasts_and_replays() -> None:
    tr = KalmanBoxTracker(TrackerSettings(motion="imm"), focal=FOCAL)
    for k in range(30):
        tr.update([det(0.5 + (0.1 if k >= 20 else 0.0))], k / 30)  # a jump at frame 20
    assert isinstance(tr._filter.imm, IMMEstimator) and tr._filter.imm.mu.sum() == pytest.approx(1.0)
    assert tr.predict(1.0).box.cx == pytest.approx(0.6, abs=0.01), "after the jump it sits on the new place"
    sigmas = [tr.update([], 1.0 + k / 30).sigma for k in range(1, 10)]
    assert all(b > a for a, b in zip(sigmas, sigmas[1:]))
    track = tr.update([det(0.62)], 1.5)  # re-acquired after a gap: ORU replay through the IMM state
    assert track.stale_s == 0 and track.box.cx == pytest.approx(0.62, abs=0.01)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 2.5),  # time step
            st.booleans(),  # a detection this frame?
            st.floats(-0.5, 1.5),
            st.floats(-0.5, 1.5),
            st.floats(0.0, 3.0),
            st.floats(0.0, 3.0),
            st.floats(0.0, 1.0),  # confidence
            st.floats(-5.0, 5.0),
            st.floats(-5.0, 5.0),  # own rates
        ),
        min_size=1,
        max_size=40,
    )
)
@pytest.mark.parametrize("motion", ["single", "imm"])
def test_the_kalman_tracker_never_returns_a_non_finite_box(motion: str, steps) -> None:
    tr = KalmanBoxTracker(TrackerSettings(motion=motion), focal=FOCAL)
    t = 0.0
    for dt, seen, cx, cy, w, h, conf, yaw, pitch in steps:
        t += dt
        dets = [Detection(Box(cx, cy, w, h), conf)] if seen else []
        for track in (tr.update(dets, t, own_rates=(yaw, pitch)), tr.predict(t + 0.5)):
            if track is not None:
                b = track.box
                assert all(math.isfinite(v) for v in (b.cx, b.cy, b.w, b.h, track.sigma, *track.velocity))
                assert b.w > 0 and b.h > 0


@pytest.mark.parametrize(("box", "message"), [((math.nan, 0.5, 0.2, 0.1), "finite"), ((0.5, 0.5, -0.2, 0.1), "≥ 0")])
def test_bad_boxes_are_a_value_error(box: tuple, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Detection(Box(*box), 0.9)


def test_a_zero_size_box_is_floored_not_fatal() -> None:
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    track = tr.update([det(0.5, w=0.0, h=0.0)], 0.0)
    assert track.box.w > 0 and math.isfinite(track.box.cx)


def test_a_repeated_gated_out_detection_restarts_the_track_at_once() -> None:
    """The target jumped (two frames agree) rather than a one-frame false positive."""
    tr = KalmanBoxTracker(TrackerSettings(reacquire_after_s=1.0), focal=FOCAL)
    for k in range(10):
        tr.update([det(0.3)], k / 30)
    assert tr.update([det(0.8)], 10 / 30).box.cx == pytest.approx(0.3, abs=0.01)
    assert tr.update([det(0.8)], 11 / 30).box.cx == pytest.approx(0.8)


def test_low_confidence_detection_used_only_when_it_agrees() -> None:
    tr = KalmanBoxTracker(TrackerSettings(reacquire_after_s=10.0), focal=FOCAL)
    for k in range(10):
        tr.update([det(0.5)], k / 10)
    near = tr.update([det(0.505, conf=0.3)], 1.0)
    assert near.stale_s == 0, "an agreeing low-confidence detection updates the track"
    far = tr.update([det(0.9, conf=0.3)], 1.1)
    assert far.stale_s > 0 and far.box.cx == pytest.approx(0.5, abs=0.01), "a disagreeing one is ignored"


def test_confident_outlier_is_gated_then_reacquired() -> None:
    tr = KalmanBoxTracker(TrackerSettings(reacquire_after_s=0.3, confirm_reacquire=False), focal=FOCAL)
    for k in range(10):
        tr.update([det(0.3)], k / 10)
    first_id = tr.predict(0.9).track_id
    # A confident box far away: rejected while the track is fresh...
    out = tr.update([det(0.8)], 1.0)
    assert out.box.cx == pytest.approx(0.3, abs=0.01) and out.stale_s > 0
    # ...accepted as a new track once the old one has gone reacquire_after_s without an update.
    out = tr.update([det(0.8)], 1.25)
    assert out.box.cx == pytest.approx(0.8) and out.track_id != first_id


def test_the_gated_detection_is_preferred_over_a_more_confident_outlier() -> None:
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    for k in range(10):
        tr.update([det(0.3)], k / 10)
    out = tr.update([det(0.9, conf=0.99), det(0.31, conf=0.6)], 1.0)
    assert out.box.cx == pytest.approx(0.31, abs=0.01) and out.stale_s == 0


def test_a_track_on_the_robot_beyond_is_handed_to_the_nearer_one_when_it_repeats() -> None:
    """A line of robots: the far one (small, where the track is) and the one directly ahead (big, apart)."""
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    for k in range(10):
        tr.update([det(0.45, w=0.2, h=0.1)], k / 15)
    first_id = tr.predict(9 / 15).track_id
    near = det(0.75, w=0.4, h=0.2, conf=0.7)  # four times the area, no overlap with the far box
    out = tr.update([det(0.45, w=0.2, h=0.1), near], 10 / 15)
    assert out.box.cx == pytest.approx(0.45, abs=0.01) and out.track_id == first_id  # one frame: not yet
    out = tr.update([det(0.45, w=0.2, h=0.1), det(0.76, w=0.4, h=0.2, conf=0.7)], 11 / 15)
    assert out.box.cx == pytest.approx(0.76, abs=0.01) and out.track_id != first_id


def test_a_missed_leader_does_not_hand_the_track_to_the_robot_beyond() -> None:
    """The leader (big) is missed; the robot beyond (a quarter of its area, off to one side) stays in view.

    The rule stops the restart: the track coasts on the leader. It does not narrow the gate, which
    widens while the track coasts and here takes the robot beyond about 1.5 s after the leader was
    last seen (within drop_after_s).
    """
    beyond = det(0.1, w=0.2, h=0.1)
    tr = KalmanBoxTracker(TrackerSettings(farther_waits=True), focal=FOCAL)
    for k in range(15):
        tr.update([det(0.7, w=0.4, h=0.2), beyond], k / 15)
    first_id = tr.predict(14 / 15).track_id
    for k in range(15, 30):  # a second without the leader
        out = tr.update([beyond], k / 15)
        assert out.track_id == first_id and out.box.cx > 0.5 and out.stale_s > 0  # coasting on the leader
    # Off, the robot beyond takes the track at the first frame without the leader.
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    for k in range(15):
        tr.update([det(0.7, w=0.4, h=0.2), beyond], k / 15)
    assert tr.update([beyond], 1.0).box.cx == pytest.approx(0.1, abs=0.01)


@pytest.mark.parametrize(
    ("settings", "other"),
    [
        (TrackerSettings(), det(0.3, w=0.2, h=0.1)),  # the rule off (the default, e.g. for a diver)
        (TrackerSettings(farther_waits=True), det(0.3, w=0.36, h=0.18)),  # the same size: the leader jumped
    ],
)
def test_a_confident_box_of_the_leader_s_size_restarts_the_track_at_once(settings, other: Detection) -> None:
    tr = KalmanBoxTracker(settings, focal=FOCAL)
    for k in range(15):
        tr.update([det(0.6, w=0.4, h=0.2)], k / 15)
    first_id = tr.predict(14 / 15).track_id
    out = tr.update([other], 15 / 15)
    assert out.track_id != first_id and out.box.cx == pytest.approx(0.3, abs=0.01) and out.stale_s == 0


def test_a_track_on_a_box_across_two_robots_is_handed_to_the_nearer_one() -> None:
    """The detector draws one box over the robot beyond and the near half of the leader, and the
    leader's own box beside it, overlapping it (IoU about 0.35: not the same box). The leader's box,
    1.8 times the area, takes the track when it repeats."""
    merged = det(0.43, w=0.34, h=0.13)
    leader = det(0.6, w=0.46, h=0.17, conf=0.8)
    assert 0.3 < merged.box.iou(leader.box) < 0.5
    tr = KalmanBoxTracker(TrackerSettings(farther_waits=True), focal=FOCAL)
    for k in range(10):
        tr.update([merged], k / 15)
    first_id = tr.predict(9 / 15).track_id
    out = tr.update([merged, leader], 10 / 15)
    assert out.box.cx == pytest.approx(0.43, abs=0.01) and out.track_id == first_id  # one frame: not yet
    out = tr.update([merged, leader], 11 / 15)
    assert out.box.cx == pytest.approx(0.6, abs=0.01) and out.track_id != first_id


@pytest.mark.parametrize(
    ("settings", "other"),
    [
        (TrackerSettings(nearer_ratio=0.0), det(0.75, w=0.4, h=0.2, conf=0.7)),  # the rule off
        (TrackerSettings(), det(0.75, w=0.22, h=0.11, conf=0.7)),  # not much bigger: a second robot, not nearer
        (TrackerSettings(), det(0.75, w=0.4, h=0.2, conf=0.3)),  # not confident
        (TrackerSettings(), det(0.46, w=0.28, h=0.14, conf=0.7)),  # overlaps the track's box (IoU 0.5): the same robot
    ],
)
def test_the_track_stays_where_no_nearer_robot_repeats(settings: TrackerSettings, other: Detection) -> None:
    tr = KalmanBoxTracker(settings, focal=FOCAL)
    for k in range(10):
        tr.update([det(0.45, w=0.2, h=0.1)], k / 15)
    for k in range(10, 14):
        out = tr.update([det(0.45, w=0.2, h=0.1), other], k / 15)
    assert out.box.cx == pytest.approx(0.45, abs=0.02) and out.stale_s == 0


@pytest.mark.parametrize(
    ("yaw", "pitch", "dx_sign", "dy_sign"), [(0.3, 0.0, 1, 0), (-0.3, 0.0, -1, 0), (0.0, 0.3, 0, 1)]
)
def test_own_rates_move_the_prediction(yaw: float, pitch: float, dx_sign: int, dy_sign: int) -> None:
    tr = KalmanBoxTracker(TrackerSettings(), focal=focal_from_fov(90.0, 1.0))
    tr.update([det(0.5)], 0.0)
    tr.update([], 0.1, own_rates=(yaw, pitch))
    track = tr.predict(0.6)  # uses the last rates for the remaining 0.5 s
    fx, fy = focal_from_fov(90.0, 1.0)
    assert track.box.cx - 0.5 == pytest.approx(dx_sign * fx * abs(yaw) * 0.6, abs=1e-6)
    assert track.box.cy - 0.5 == pytest.approx(dy_sign * fy * abs(pitch) * 0.6, abs=1e-6)


def test_own_rates_ignored_when_ego_motion_off() -> None:
    tr = KalmanBoxTracker(TrackerSettings(ego_motion=False), focal=FOCAL)
    tr.update([det(0.5)], 0.0)
    assert tr.update([], 0.5, own_rates=(1.0, 1.0)).box.cx == pytest.approx(0.5)


def test_covariance_stays_symmetric_positive_definite_over_a_noisy_run() -> None:
    rng = random.Random(3)
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    t = 0.0
    for _ in range(600):
        t += rng.choice((0.0, 0.01, 0.066, 0.3))
        dets = [det(0.5 + rng.gauss(0, 0.05), 0.5, 0.2 * math.exp(rng.gauss(0, 0.2)))] if rng.random() < 0.7 else []
        tr.update(dets, t, own_rates=(rng.uniform(-1, 1), rng.uniform(-1, 1)))
        if tr._P is not None:
            P = tr._P
            assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0) and np.all(np.isfinite(tr._x))


def test_reset_forgets_the_target() -> None:
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    tr.update([det(0.5)], 0.0)
    tr.reset()
    assert tr.predict(0.1) is None and tr.update([], 0.2) is None


@pytest.mark.skipif(not (SHARED / "data/diver-trajectories/valid").is_dir(), reason="shared data absent")
def test_on_real_diver_trajectories_never_reports_a_box_past_drop_after_s() -> None:
    from convoy.bench.tracker import Scenario, evaluate

    paths = sorted((SHARED / "data/diver-trajectories/valid").glob("pool_scuba_00*_A.txt"))[:2]
    base = TrackerSettings()
    result = evaluate(paths, {"kalman": base, "hold": replace(base, name="hold")}, Scenario(), seeds=(0,))
    for name, after in result["max_box_after_last_detection_s"].items():
        assert 1.9 <= after <= base.drop_after_s + 1e-9, (name, after)
    for row in result["gap_iou"]:
        assert row["frames"] > 0 and 0.0 < row["kalman"] <= 1.0
    # During short gaps the filtered box still overlaps the truth well.
    assert result["gap_iou"][0]["kalman"] > 0.5


def test_an_edge_just_inside_the_border_is_reported_on_it() -> None:
    """A target cut by the image: its visible edge is the border, blurred by the detector's noise."""
    rng = random.Random(2)
    tr = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    off = KalmanBoxTracker(TrackerSettings(border_snap_sigmas=0.0), focal=FOCAL)
    for k in range(30):
        x0 = abs(rng.gauss(0, 0.004))  # the true edge is at 0; the detector puts it just inside
        box = Box.from_xyxy(x0, 0.3, 0.35 + rng.gauss(0, 0.004), 0.6)
        track, plain = (t.update([Detection(box, 0.9)], k / 30) for t in (tr, off))
    assert track.box.xyxy()[0] == 0.0 < plain.box.xyxy()[0]
    assert track.box.xyxy()[2] == pytest.approx(plain.box.xyxy()[2]), "the far edge is not moved"
    inner = KalmanBoxTracker(TrackerSettings(), focal=FOCAL)
    for k in range(30):
        inner.update([det(0.5)], k / 30)
    assert inner.predict(1.0).box.xyxy()[0] == pytest.approx(0.4, abs=1e-3), "an edge far from the border stays"
