"""Settings of perception: which detector and how the box tracker behaves (robot TOML)."""

from __future__ import annotations

from dataclasses import dataclass

from convoy.perception.registry import DETECTORS, TRACKERS
from convoy.settings import setting


@dataclass(frozen=True)
class DetectorSettings:
    """``[detector]``: the detector chosen by name from the registry, its weights and how it runs.

    ``name`` is a name in :data:`convoy.perception.registry.DETECTORS` (``reduced_yolo``,
    ``tiny_yolov2``, ``vgg16a`` …, ``rrolo``, ``mdpm``, ``model_free``). An empty ``weights`` means the shipped weights of that detector,
    ``<robot dir>/weights/<name>.pt``; a relative path is taken relative to the robot TOML's directory.
    ``backend = "onnx"`` runs the network with ONNX Runtime (exported from the ``.pt`` file on first
    use when no ``.onnx`` file sits beside it); ``"torch"`` runs it in PyTorch. ``threads`` is the
    number of intra-op threads: 1 by default so that inference never starves the tracker and servo.
    """

    name: str = setting("reduced_yolo", choices=tuple(DETECTORS), doc="detector registry name")
    weights: str = setting("", doc="path to weights; empty = the shipped weights for this detector")
    backend: str = setting("onnx", choices=("torch", "onnx"), doc="inference engine")
    threads: int = setting(1, ge=1, le=64, doc="intra-op inference threads")
    confidence: float | None = setting(
        None,
        ge=0,
        le=1,
        doc="detections below this confidence are dropped; unset = the threshold stored with the weights "
        "(chosen on validation data at precision ≥ 0.95), 0.5 when the weights carry none",
    )
    nms_iou: float = setting(0.45, gt=0, le=1, doc="boxes overlapping a stronger one by more than this IoU are dropped")
    max_detections: int = setting(10, ge=1, le=1000, doc="at most this many boxes per frame, strongest first")


@dataclass(frozen=True)
class TrackerSettings:
    """``[tracker]``: the single-target Kalman box tracker (``convoy.perception.tracker``).

    Units: boxes are normalised image coordinates, times are seconds. Position noise is given in box
    widths/heights (so it scales with the box, as in BoT-SORT), size noise in log units (relative).
    The noise defaults were fitted on the train split of the real diver trajectories and chosen on
    the valid split (``convoy bench tracker --fit``, README "Tracking and control"); the filter's
    motion model is described in :mod:`convoy.perception.filters`.
    """

    name: str = setting(
        "kalman",
        choices=tuple(TRACKERS),
        doc="tracker from the registry: kalman (filtered) or hold (last box, a baseline)",
    )
    drop_after_s: float = setting(
        2.0, gt=0, le=60, doc="drop the track this long after the last accepted detection (the paper's 2 s)"
    )
    high_confidence: float = setting(
        0.5, ge=0, le=1, doc="detections at or above this update the track if they pass the wide gate"
    )
    low_confidence: float = setting(
        0.1, ge=0, le=1, doc="detections in [low, high) are used only inside the strict gate (ByteTrack's second pass)"
    )
    init_confidence: float = setting(0.5, ge=0, le=1, doc="the least confidence that starts a new track")
    gate_chi2: float = setting(
        9.4877, gt=0, doc="strict Mahalanobis gate (chi-square, 4 dof; 9.4877 = 95 %) for low-confidence detections"
    )
    wide_gate_chi2: float = setting(
        18.467, gt=0, doc="gate for high-confidence detections (chi-square, 4 dof; 18.467 = 99.9 %)"
    )
    reacquire_after_s: float = setting(
        0.0,
        ge=0,
        le=60,
        doc="a confident detection outside the gate restarts the track once the track has had no update this long",
    )
    confirm_reacquire: bool = setting(
        True,
        doc="a confident detection outside the gate also restarts the track when it repeats (IoU ≥ 0.3) the one "
        "rejected the frame before: the target jumped, not a one-frame false positive",
    )
    nearer_ratio: float = setting(
        1.5,
        ge=0,
        doc="a confident detection apart from the one continuing the track (IoU < 0.5) with at least this many times "
        "its area takes the track over when it repeats the frame after: in a line of robots the one directly ahead "
        "is the nearest, so the largest; 0 = off",
    )
    farther_waits: bool = setting(
        False,
        doc="a confident detection outside the gate with at most 1/nearer_ratio of the last observed box's area does "
        "not restart the track, which coasts instead: in a line of robots it is the one beyond the leader "
        "(off by default: a diver is one target; on in the shipped robot files)",
    )
    motion: str = setting(
        "imm",
        choices=("single", "imm"),
        doc="the filter: one motion model (convoy.perception.filters), or an IMM of a quiet and a jumpy version of it",
    )
    jump_factor: float = setting(8.0, ge=1, doc="imm: the jump model's levels wander this many times faster")
    jump_rate_hz: float = setting(0.5, gt=0, doc="imm: rate of switching from quiet into a jump")
    settle_rate_hz: float = setting(5.0, gt=0, doc="imm: rate of settling from a jump back to quiet")
    pos_level_std: float = setting(0.0551, gt=0, doc="the centre's level: random walk, box sizes per √s (std)")
    pos_vel_std: float = setting(0.9073, gt=0, doc="the centre's velocity: stationary std, box sizes per s")
    pos_vel_tau_s: float = setting(0.0938, gt=0, doc="the centre's velocity decays with this time constant")
    pos_dev_std: float = setting(
        0.0251, gt=0, doc="the centre's short swing about its level: stationary std, box sizes"
    )
    pos_dev_tau_s: float = setting(0.7777, gt=0, doc="the centre's swing dies out with this time constant")
    pos_revert_tau_s: float = setting(
        11.365,
        gt=0,
        doc="the centre's level returns to the set point (the servo's desired centre) with this time constant",
    )
    scale_level_std: float = setting(0.1454, gt=0, doc="the log scale's level (½ ln area): random walk per √s (std)")
    scale_vel_std: float = setting(0.14, gt=0, doc="the log scale's velocity: stationary std, per s")
    scale_vel_tau_s: float = setting(0.605, gt=0, doc="the log scale's velocity decays with this time constant")
    scale_dev_std: float = setting(0.0679, gt=0, doc="the log scale's short swing about its level: stationary std")
    scale_dev_tau_s: float = setting(0.5971, gt=0, doc="the log scale's swing dies out with this time constant")
    scale_revert_tau_s: float = setting(
        7.5333, gt=0, doc="the log scale returns to the set point (the servo's desired area) with this time constant"
    )
    aspect_level_std: float = setting(0.0749, gt=0, doc="the log aspect's level (½ ln w/h): random walk per √s (std)")
    aspect_vel_std: float = setting(0.0721, gt=0, doc="the log aspect's velocity: stationary std, per s")
    aspect_vel_tau_s: float = setting(0.6264, gt=0, doc="the log aspect's velocity decays with this time constant")
    aspect_dev_std: float = setting(0.0846, gt=0, doc="the log aspect's short swing about its level: stationary std")
    aspect_dev_tau_s: float = setting(0.6262, gt=0, doc="the log aspect's swing dies out with this time constant")
    meas_pos_std: float = setting(
        0.03, gt=0, doc="measurement noise of the centre, in box sizes (std; BoT-SORT uses 1/20)"
    )
    meas_size_std: float = setting(0.03, gt=0, doc="measurement noise of log width and log height (std)")
    border_snap_sigmas: float = setting(
        1.0,
        ge=0,
        le=10,
        doc="a box edge estimated within this many standard deviations of the image border is reported on it "
        "(a target cut by the image keeps its edge there); 0 = off",
    )
    oru: bool = setting(
        True, doc="OC-SORT observation-centric re-update: on re-acquisition replay a straight path through the gap"
    )
    oru_step_s: float = setting(0.1, gt=0, le=1, doc="time step of the virtual observations replayed by ORU")
    ego_motion: bool = setting(True, doc="fold the follower's own yaw and pitch rates into the prediction")

    def __post_init__(self) -> None:
        if self.low_confidence > self.high_confidence:
            raise ValueError(
                f"tracker.low_confidence must be ≤ tracker.high_confidence ({self.high_confidence}), "
                f"got {self.low_confidence}"
            )
        if self.gate_chi2 > self.wide_gate_chi2:
            raise ValueError(
                f"tracker.gate_chi2 must be ≤ tracker.wide_gate_chi2 ({self.wide_gate_chi2}), got {self.gate_chi2}"
            )
