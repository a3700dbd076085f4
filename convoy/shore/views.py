"""The viewable channels: what the fleet says, as Foxglove messages (protobuf, Foxglove's schemas).

Foxglove cannot decode msgpack, so a recording keeps the raw wire messages for replay and adds
these channels for looking, and the live view serves the same ones:

- ``/<robot>/camera``: each camera frame as ``foxglove.CompressedImage`` (frame ``<robot>/camera``),
- ``/<robot>/camera/annotations``: ``foxglove.ImageAnnotations`` stamped with the frame they belong
  to (the telemetry's ``frame_stamp``): the detection (green), the track (orange) and a label,
- ``/tf``: ``foxglove.FrameTransforms`` world → ``<robot>`` from the world's ``sim/truth``,
- ``/scene``: ``foxglove.SceneUpdate``, one box per robot in the world frame, named,
- ``/chain``: ``foxglove.Log``, one line each time the chain changes.

:class:`ViewBuilder` is pure (times passed in); the Foxglove SDK is imported only when it is used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from convoy.types import Box
from convoy.wire import CameraFrame, Telemetry, WireError, WorldTruth, decode, keys

ROBOT_SIZE_M = (0.65, 0.45, 0.13)  # an Aqua's shell, length × width × height, for the 3D scene
DETECTION_RGBA = (0.1, 0.9, 0.2, 1.0)
TRACK_RGBA = (1.0, 0.6, 0.0, 1.0)


@dataclass(frozen=True)
class View:
    """One viewable message: its topic, Foxglove schema (``foxglove.Schema``), encoded bytes and times (ns)."""

    topic: str
    schema: Any
    data: bytes
    log_time: int
    publish_time: int


def ns(t: float) -> int:
    """Seconds (a message's ``t``) as the unsigned nanoseconds MCAP and Foxglove take (0 before the epoch)."""
    return max(0, round(t * 1e9))


def quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation yaw about z, then pitch about y, then roll about x."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


class ViewBuilder:
    """Turns a fleet's samples into :class:`View` s (call in arrival order)."""

    def __init__(self, fleet: str) -> None:
        self.fleet = fleet
        self._truth_key = keys.truth(fleet)
        self._size: dict[str, tuple[int, int]] = {}  # each camera's last frame size, for the annotations
        self._chain: list[str] | None = None

    def on_sample(self, key: str, payload: bytes, log_time: int) -> list[View]:
        """The views of one raw sample (none for keys that have none, or for what does not decode)."""
        try:
            if key == self._truth_key:
                return self._truth(decode(payload, expect=WorldTruth), log_time)  # type: ignore[arg-type]
            parsed = keys.parse_robot_topic(self.fleet, key)
            if parsed is None:
                return []
            robot, topic = parsed
            if topic == "camera":
                return self._camera(robot, decode(payload, expect=CameraFrame), log_time)  # type: ignore[arg-type]
            if topic == "telemetry":
                return self._annotations(robot, decode(payload, expect=Telemetry), log_time)  # type: ignore[arg-type]
        except WireError:
            pass  # the raw channel keeps it; there is nothing to look at
        return []

    def on_chain(self, chain: Sequence[str], log_time: int) -> list[View]:
        """A ``/chain`` log line when the chain differs from the last one seen."""
        from foxglove.messages import Log, LogLevel, Timestamp

        if self._chain == list(chain):
            return []
        self._chain = list(chain)
        msg = Log(
            timestamp=Timestamp(log_time // 10**9, log_time % 10**9),
            level=LogLevel.Info,
            name="chain",
            message="chain: " + (" <- ".join(chain) if chain else "(none)"),
        )
        return [View("/chain", Log.get_schema(), msg.encode(), log_time, log_time)]

    def _camera(self, robot: str, frame: CameraFrame, log_time: int) -> list[View]:
        from foxglove.messages import CompressedImage

        self._size[robot] = (frame.width, frame.height)
        if frame.encoding != "jpeg":
            return []  # raw bgr8 frames stay in the raw channel only
        msg = CompressedImage(timestamp=_stamp(frame.t), frame_id=f"{robot}/camera", data=frame.data, format="jpeg")
        return [View(f"/{robot}/camera", CompressedImage.get_schema(), msg.encode(), log_time, ns(frame.t))]

    def _annotations(self, robot: str, tel: Telemetry, log_time: int) -> list[View]:
        from foxglove.messages import Color, ImageAnnotations, Point2, TextAnnotation

        w, h = self._size.get(robot, (320, 240))
        points, texts = [], []
        for box, rgba in (
            (tel.detection.box if tel.detection else None, DETECTION_RGBA),
            (tel.track.box if tel.track else None, TRACK_RGBA),
        ):
            if box is not None:
                points.append(_outline(box, w, h, rgba, tel.frame_stamp))
        caption = f"{robot} {tel.mode}"
        if tel.detection is not None:
            caption += f"  det {tel.detection.confidence:.2f}"
        if tel.track is not None:
            caption += f"  track {tel.track.track_id} stale {tel.track.stale_s:.1f}s"
        texts.append(
            TextAnnotation(
                timestamp=_stamp(tel.frame_stamp),
                position=Point2(x=4.0, y=14.0),
                text=caption,
                font_size=12.0,
                text_color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                background_color=Color(r=0.0, g=0.0, b=0.0, a=0.5),
            )
        )
        msg = ImageAnnotations(points=points, texts=texts)
        return [
            View(
                f"/{robot}/camera/annotations",
                ImageAnnotations.get_schema(),
                msg.encode(),
                log_time,
                ns(tel.frame_stamp),
            )
        ]

    def _truth(self, truth: WorldTruth, log_time: int) -> list[View]:
        from foxglove.messages import (
            Color,
            CubePrimitive,
            FrameTransform,
            FrameTransforms,
            Pose,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            TextPrimitive,
            Vector3,
        )

        stamp, transforms, entities = _stamp(truth.t), [], []
        for robot, p in sorted(truth.poses.items()):
            qx, qy, qz, qw = quaternion(p.roll, p.pitch, p.yaw)
            transforms.append(
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id="world",
                    child_frame_id=robot,
                    translation=Vector3(x=p.x, y=p.y, z=p.z),
                    rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
                )
            )
            pose = Pose(position=Vector3(x=p.x, y=p.y, z=p.z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))
            label = Pose(position=Vector3(x=p.x, y=p.y, z=p.z + 0.4), orientation=Quaternion(w=1.0))
            entities.append(
                SceneEntity(
                    timestamp=stamp,
                    frame_id="world",
                    id=robot,
                    cubes=[
                        CubePrimitive(
                            pose=pose,
                            size=Vector3(x=ROBOT_SIZE_M[0], y=ROBOT_SIZE_M[1], z=ROBOT_SIZE_M[2]),
                            color=Color(r=1.0, g=0.35, b=0.1, a=0.9),
                        )
                    ],
                    texts=[
                        TextPrimitive(
                            pose=label,
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                            text=robot,
                        )
                    ],
                )
            )
        pt = ns(truth.t)
        return [
            View("/tf", FrameTransforms.get_schema(), FrameTransforms(transforms=transforms).encode(), log_time, pt),
            View("/scene", SceneUpdate.get_schema(), SceneUpdate(entities=entities).encode(), log_time, pt),
        ]


def _stamp(t: float) -> Any:
    from foxglove.messages import Timestamp

    n = ns(t)
    return Timestamp(n // 10**9, n % 10**9)


def _outline(box: Box, w: int, h: int, rgba: tuple[float, ...], t: float) -> Any:
    from foxglove.messages import Color, Point2, PointsAnnotation, PointsAnnotationType

    x0, x1 = (box.cx - box.w / 2) * w, (box.cx + box.w / 2) * w
    y0, y1 = (box.cy - box.h / 2) * h, (box.cy + box.h / 2) * h
    corners = [Point2(x=x0, y=y0), Point2(x=x1, y=y0), Point2(x=x1, y=y1), Point2(x=x0, y=y1)]
    return PointsAnnotation(
        timestamp=_stamp(t),
        type=PointsAnnotationType.LineLoop,
        points=corners,
        thickness=2.0,
        outline_color=Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
    )
