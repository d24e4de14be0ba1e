"""One MCAP recording: the firmware's decoded state on named topics in Foxglove's schemas.

Written with the Foxglove SDK (``foxglove-sdk``): its well-known schemas (``PoseInFrame``,
``SceneUpdate``, ``Log``) are what Foxglove's 3D and log panels draw without any set-up, it
ships as one abi3 wheel per platform (aarch64 included, so a Raspberry Pi installs it without a
compiler) with no protobuf dependency, and the same channels can later be served live over its
WebSocket protocol. Numeric series with no well-known schema (wheel speeds, errors, counters,
raw CAN frames) are JSON messages with a JSON schema: Foxglove plots any field of them.

Every message is stamped with the caller's time base (:meth:`Recording.tick`'s ``t_ns``):
simulated time in ``sim``, the tick's deadline in wall time in ``run``. Poses are in the frame
:data:`FRAME` (the trajectory's plane, z = 0, yaw about z).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omr_fw.errors import UsageError
from omr_fw.runtime import blackbox as bb
from omr_fw.runtime.status import FirmwareStatus
from omr_fw.telemetry.scene import ESTIMATE, GHOST, TRUTH, Footprint, RobotDrawing

#: The frame every pose and the path are given in.
FRAME = "world"

#: Topics of the firmware's side (``run`` and ``sim``).
TOPIC_POSE = "/firmware/pose"
TOPIC_REFERENCE = "/reference/pose"
TOPIC_PATH = "/reference/path"
TOPIC_WHEELS = "/firmware/wheels"
TOPIC_ERRORS = "/firmware/errors"
TOPIC_COUNTERS = "/firmware/counters"
TOPIC_LOG = "/firmware/log"
TOPIC_STATE = "/firmware/state"
#: The robot drawn at its estimated pose and the reference robot as a ghost (entities
#: :data:`ENTITY_ROBOT`, :data:`ENTITY_REFERENCE`), at the scene rate.
TOPIC_SCENE = "/robot/scene"
#: The LTV gains K1, K2, K3 of the table row in use, at the scene rate.
TOPIC_GAINS = "/controller/gains"
ENTITY_ROBOT = "robot"
ENTITY_REFERENCE = "reference"
#: Topics only the simulation has: the emulator's ground truth and the bus as a whole.
TOPIC_TRUTH = "/truth/pose"
TOPIC_TRUTH_ERRORS = "/truth/errors"
#: The emulator's body velocity and wheel speeds (``omr-hil emulate --record``).
TOPIC_TRUTH_MOTION = "/truth/motion"
#: The robot drawn at the ground-truth pose (entity :data:`ENTITY_TRUTH`), at the scene rate.
TOPIC_TRUTH_SCENE = "/truth/scene"
ENTITY_TRUTH = "truth"
TOPIC_CAN = "/can/frames"

_NUMBER = {"type": "number"}
_WHEELS = {"type": "array", "items": _NUMBER, "minItems": 4, "maxItems": 4}


def _object(**props: Any) -> dict[str, Any]:
    return {"type": "object", "properties": props, "required": list(props)}


#: The JSON schemas other writers of the same topics share.
WHEELS_SCHEMA = _object(tick=_NUMBER, setpoint_rad_s=_WHEELS, feedback_rad_s=_WHEELS)
ERRORS_SCHEMA = _object(tick=_NUMBER, row=_NUMBER, e_xr_m=_NUMBER, e_yr_m=_NUMBER,
                        e_phi_rad=_NUMBER)
_COUNTERS_SCHEMA = _object(tick=_NUMBER, frames_tx=_NUMBER, frames_accepted=_NUMBER,
                           frames_rejected=_NUMBER, send_errors=_NUMBER, overruns=_NUMBER,
                           rejected_by_reason={"type": "object",
                                               "additionalProperties": _NUMBER})
_NAME = {"type": "string"}
_STATE_SCHEMA = _object(tick=_NUMBER, row=_NUMBER, state=_NAME, fault=_NAME, refusal=_NAME)
_TRUTH_ERRORS_SCHEMA = _object(tick=_NUMBER, row=_NUMBER, pos_err_m=_NUMBER,
                               heading_err_deg=_NUMBER, speed_err_m_s=_NUMBER,
                               yaw_rate_err_rad_s=_NUMBER)
#: K = diag(K1, K2, K3) of eq. 19 on the robot-frame errors (e_xr, e_yr, e_phi).
GAINS_SCHEMA = _object(tick=_NUMBER, row=_NUMBER, k1_1_s=_NUMBER, k2_1_s=_NUMBER,
                       k3_1_s=_NUMBER)
_TRUTH_MOTION_SCHEMA = _object(vx_m_s=_NUMBER, vy_m_s=_NUMBER, omega_rad_s=_NUMBER,
                               wheel_rad_s=_WHEELS)
_CAN_SCHEMA = _object(id=_NUMBER, extended={"type": "boolean"}, dlc=_NUMBER,
                      data={"type": "string", "description": "payload, hex"},
                      sender={"type": "string", "description": "the DBC's sending node"})

#: Install hint of the extra, the one wording of the missing-extra error.
EXTRA_HINT = "pip install 'omr-fw[telemetry]'"


def _json_channel(fg: Any, topic: str, name: str, schema: dict[str, Any], ctx: Any) -> Any:
    """A JSON channel whose schema has a name (Foxglove lists topics by it)."""
    data = json.dumps(schema, sort_keys=True).encode()
    return fg.Channel(topic, message_encoding="json", context=ctx,
                      schema=fg.Schema(name=name, encoding="jsonschema", data=data))


def foxglove_sdk(flag: str) -> Any:
    """The SDK's modules, or the one-line error naming ``flag`` and the extra."""
    return _foxglove(flag)


def json_channel(fg: Any, topic: str, name: str, schema: dict[str, Any], ctx: Any) -> Any:
    """A JSON channel with a named JSON schema (:func:`_json_channel`)."""
    return _json_channel(fg, topic, name, schema, ctx)


def _foxglove(flag: str) -> Any:
    try:
        # The extra may be absent: one error line then, not an ImportError at start-up.
        import foxglove  # noqa: PLC0415
        import foxglove.channels  # noqa: PLC0415
        import foxglove.messages  # noqa: PLC0415
    except ImportError:
        raise UsageError(f"recording needs the Foxglove SDK: {EXTRA_HINT}", flag) from None
    return foxglove


def require_sdk(flag: str = "--record") -> None:
    """Raise the one-line error now when the extra is absent (before a bus is opened)."""
    _foxglove(flag)


def stamp(m: Any, t_ns: int) -> Any:
    """``t_ns`` as a ``foxglove.Timestamp`` (``m``: the SDK's messages module)."""
    return m.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def pose_in_frame(m: Any, t_ns: int, x_m: float, y_m: float, phi_rad: float) -> Any:
    """A planar pose in :data:`FRAME` as a ``foxglove.PoseInFrame`` (heading about z)."""
    half = 0.5 * phi_rad
    return m.PoseInFrame(timestamp=stamp(m, t_ns), frame_id=FRAME, pose=m.Pose(
        position=m.Vector3(x=x_m, y=y_m, z=0.0),
        orientation=m.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))))


class Recording:
    """The channels of one run and the firmware-side messages of each tick.

    The channels go to an MCAP file (``path``), to a live WebSocket server (``serve``, an
    address of :func:`omr_fw.telemetry.live.parse_address`), or to both: one SDK context
    feeds every sink, so the file and the live view hold the same topics. ``columns``: the
    tables' reference columns ``x_m``, ``y_m``, ``phi_rad`` (the path is written at the first
    tick; the reference pose of each running tick is read from it).
    A fresh SDK context per recording keeps two recordings in one process apart. Without
    ``firmware`` (the emulator's recording) only the ground truth is recorded.

    With a ``footprint`` the robot is drawn as a scene (:mod:`omr_fw.telemetry.scene`), and
    the gains of the row in use go out with it (``columns`` then has ``k1_1_s``, ``k2_1_s``,
    ``k3_1_s``): every ``scene_every`` ticks (:func:`~omr_fw.telemetry.scene.scene_every`),
    or ground-truth samples in the emulator's recording.
    """

    def __init__(self, path: str | Path | None, columns: dict[str, Sequence[float]], *,
                 truth: bool = False, flag: str = "--record",
                 serve: tuple[str, int] | None = None, firmware: bool = True,
                 footprint: Footprint | None = None, scene_every: int = 1) -> None:
        fg = _foxglove(flag if path is not None else "--foxglove")
        ch = fg.channels
        m = fg.messages

        self._m = m
        self._ctx = ctx = fg.Context()
        self._writer: Any = None
        self._server: Any = None
        #: The ``ws://`` address of the live view, "" without one.
        self.url = ""
        if path is not None:
            try:
                self._writer = fg.open_mcap(str(path), allow_overwrite=True, context=ctx)
            except Exception as exc:  # the SDK raises its own error types for I/O failures
                raise UsageError(f"cannot record to this file ({exc})", f"{flag} {path}") \
                    from None
        self._subscriptions: Any = None
        if serve is not None:
            from omr_fw.telemetry.live import Subscriptions, start_server, url_of  # noqa: PLC0415

            self._subscriptions = Subscriptions((TOPIC_PATH,))
            try:
                self._server = start_server(fg, ctx, serve, self._subscriptions)
            except UsageError:
                self.close()
                raise
            self.url = url_of(self._server, serve)
        self._cols = columns
        if firmware:   # the emulator's own recording has none of the firmware's topics
            self._pose = ch.PoseInFrameChannel(TOPIC_POSE, context=ctx)
            self._ref = ch.PoseInFrameChannel(TOPIC_REFERENCE, context=ctx)
            self._path = ch.SceneUpdateChannel(TOPIC_PATH, context=ctx)
            self._log = ch.LogChannel(TOPIC_LOG, context=ctx)
            self._wheels = _json_channel(fg, TOPIC_WHEELS, "omr.Wheels", WHEELS_SCHEMA, ctx)
            self._errors = _json_channel(fg, TOPIC_ERRORS, "omr.ControllerErrors",
                                         ERRORS_SCHEMA, ctx)
            self._counters = _json_channel(fg, TOPIC_COUNTERS, "omr.Counters",
                                           _COUNTERS_SCHEMA, ctx)
            self._state = _json_channel(fg, TOPIC_STATE, "omr.State", _STATE_SCHEMA, ctx)
        if truth or not firmware:
            self._truth = ch.PoseInFrameChannel(TOPIC_TRUTH, context=ctx)
        self._drawing: RobotDrawing | None = None
        self._every = max(1, scene_every)
        self._truth_samples = 0
        if footprint is not None:
            self._drawing = RobotDrawing(m, footprint, FRAME)
            if firmware:
                self._scene = ch.SceneUpdateChannel(TOPIC_SCENE, context=ctx)
                self._gains = _json_channel(fg, TOPIC_GAINS, "omr.Gains", GAINS_SCHEMA, ctx)
            if truth or not firmware:
                self._truth_scene = ch.SceneUpdateChannel(TOPIC_TRUTH_SCENE, context=ctx)
        if not firmware:
            self._truth_motion = _json_channel(fg, TOPIC_TRUTH_MOTION, "omr.TruthMotion",
                                               _TRUTH_MOTION_SCHEMA, ctx)
        if truth or not firmware:
            self._can = _json_channel(fg, TOPIC_CAN, "omr.CanFrame", _CAN_SCHEMA, ctx)
        if truth:
            self._truth_errors = _json_channel(fg, TOPIC_TRUTH_ERRORS, "omr.TrackingErrors",
                                               _TRUTH_ERRORS_SCHEMA, ctx)
        self._path_written = False
        self._last: tuple[Any, Any, Any] | None = None
        self._last_rejected = -1

    # ------------------------------------------------------------------ messages
    def _stamp(self, t_ns: int) -> Any:
        return stamp(self._m, t_ns)

    def _pose_msg(self, t_ns: int, x_m: float, y_m: float, phi_rad: float) -> Any:
        return pose_in_frame(self._m, t_ns, x_m, y_m, phi_rad)

    def _write_path(self, t_ns: int) -> None:
        m = self._m
        points = [m.Point3(x=float(x), y=float(y), z=0.0)
                  for x, y in zip(self._cols["x_m"], self._cols["y_m"], strict=True)]
        line = m.LinePrimitive(type=m.LinePrimitiveLineType.LineStrip, thickness=0.01,
                               points=points, color=m.Color(r=0.2, g=0.6, b=1.0, a=1.0),
                               pose=m.Pose(position=m.Vector3(),
                                           orientation=m.Quaternion(w=1.0)))
        entity = m.SceneEntity(timestamp=self._stamp(t_ns), frame_id=FRAME, id="path",
                               lines=[line])
        self._path.log(m.SceneUpdate(entities=[entity]), log_time=t_ns)
        self._path_written = True

    def tick(self, t_ns: int, row: Sequence[float], st: FirmwareStatus) -> None:
        """One firmware tick: ``row`` is its black-box row (:data:`bb.FIELDS`), ``st`` its status.

        The black box holds what the firmware used (wheel feedback, the controller's errors);
        the status adds the counters. The reference pose is written on running ticks only
        (a table row is in use then); state, fault and start refusal go to the log when they
        change, and every tick to the state topic (a live client that joins mid-run sees the
        state at once, and Foxglove's state-transitions panel draws it). The path goes out at
        the first tick, and again after a live client subscribed to it (so with a file as
        well, the file holds it once more per such client).
        """
        subs = self._subscriptions
        if not self._path_written or (subs is not None and subs.due):
            if subs is not None:
                subs.due = False
            self._write_path(t_ns)
        k = int(row[bb.TICK])
        self._pose.log(self._pose_msg(t_ns, row[bb.X_M], row[bb.Y_M], row[bb.PHI_RAD]),
                       log_time=t_ns)
        r = int(row[bb.ROW])
        if r >= 0:
            cols = self._cols
            self._ref.log(self._pose_msg(t_ns, float(cols["x_m"][r]), float(cols["y_m"][r]),
                                         float(cols["phi_rad"][r])), log_time=t_ns)
        self._wheels.log({"tick": k,
                          "setpoint_rad_s": [row[bb.CMD_W1], row[bb.CMD_W2], row[bb.CMD_W3],
                                             row[bb.CMD_W4]],
                          "feedback_rad_s": [row[bb.FB_W1], row[bb.FB_W2], row[bb.FB_W3],
                                             row[bb.FB_W4]]}, log_time=t_ns)
        self._errors.log({"tick": k, "row": r, "e_xr_m": row[bb.E_XR_M],
                          "e_yr_m": row[bb.E_YR_M], "e_phi_rad": row[bb.E_PHI_RAD]},
                         log_time=t_ns)
        self._counters.log({"tick": k, "frames_tx": st.frames_tx,
                            "frames_accepted": st.frames_accepted,
                            "frames_rejected": st.frames_rejected,
                            "send_errors": st.send_errors, "overruns": st.overruns,
                            "rejected_by_reason": st.rejected_by_reason}, log_time=t_ns)
        self._state.log({"tick": k, "row": r, "state": st.state.name, "fault": st.fault.name,
                         "refusal": st.refusal.name}, log_time=t_ns)
        now = (st.state, st.fault, st.refusal)
        if now != self._last:
            self._log_change(t_ns, k, now)
            self._last = now
        if self._drawing is not None and k % self._every == 0:
            self._draw(t_ns, k, r, row)

    def _draw(self, t_ns: int, k: int, r: int, row: Sequence[float]) -> None:
        """The scene of tick ``k`` (estimate, and the ghost on row ``r``) and the gains."""
        drawing = self._drawing
        assert drawing is not None
        stamp_ = self._stamp(t_ns)
        entities = [drawing.entity(stamp_, ENTITY_ROBOT,
                                   (row[bb.X_M], row[bb.Y_M], row[bb.PHI_RAD]), ESTIMATE)]
        if r >= 0:
            cols = self._cols
            entities.append(drawing.entity(
                stamp_, ENTITY_REFERENCE,
                (float(cols["x_m"][r]), float(cols["y_m"][r]), float(cols["phi_rad"][r])),
                GHOST))
            self._gains.log({"tick": k, "row": r, "k1_1_s": float(cols["k1_1_s"][r]),
                             "k2_1_s": float(cols["k2_1_s"][r]),
                             "k3_1_s": float(cols["k3_1_s"][r])}, log_time=t_ns)
        self._scene.log(self._m.SceneUpdate(entities=entities), log_time=t_ns)

    def _draw_truth(self, t_ns: int, x_m: float, y_m: float, phi_rad: float) -> None:
        drawing = self._drawing
        if drawing is None:
            return
        self._truth_samples += 1
        if (self._truth_samples - 1) % self._every:
            return
        entity = drawing.entity(self._stamp(t_ns), ENTITY_TRUTH, (x_m, y_m, phi_rad), TRUTH)
        self._truth_scene.log(self._m.SceneUpdate(entities=[entity]), log_time=t_ns)

    def _log_change(self, t_ns: int, k: int, now: tuple[Any, Any, Any]) -> None:
        m = self._m
        state, fault, refusal = now
        faulted = fault.name != "NONE"
        text = f"tick {k}: state {state.name}"
        if faulted:
            text += f", fault {fault.name}"
        if refusal.name != "NONE":
            text += f", start refused ({refusal.name})"
        level = m.LogLevel.Error if faulted else (
            m.LogLevel.Warning if refusal.name != "NONE" else m.LogLevel.Info)
        self._log.log(m.Log(timestamp=self._stamp(t_ns), level=level, message=text,
                            name="omr-fw"), log_time=t_ns)

    def truth(self, t_ns: int, k: int, row: int, pose_m_rad: tuple[float, float, float],
              errors: tuple[float, float, float, float] | None) -> None:
        """The emulator's ground truth at tick ``k``.

        ``errors`` (running ticks only): position [m], heading [deg], speed [m/s] and yaw rate
        [rad/s] against table row ``row``.
        """
        x, y, phi = pose_m_rad
        self._truth.log(self._pose_msg(t_ns, x, y, phi), log_time=t_ns)
        self._draw_truth(t_ns, x, y, phi)
        if errors is not None:
            pos, head, speed, yaw = errors
            self._truth_errors.log({"tick": k, "row": row, "pos_err_m": pos,
                                    "heading_err_deg": head, "speed_err_m_s": speed,
                                    "yaw_rate_err_rad_s": yaw}, log_time=t_ns)

    def truth_motion(self, t_ns: int, pose_m_rad: tuple[float, float, float],
                     body: tuple[float, float, float],
                     wheel_rad_s: tuple[float, float, float, float]) -> None:
        """The emulator's pose, body velocity [m/s, m/s, rad/s] and wheel speeds [rad/s]."""
        x, y, phi = pose_m_rad
        self._truth.log(self._pose_msg(t_ns, x, y, phi), log_time=t_ns)
        self._draw_truth(t_ns, x, y, phi)
        vx, vy, omega = body
        self._truth_motion.log({"vx_m_s": vx, "vy_m_s": vy, "omega_rad_s": omega,
                                "wheel_rad_s": list(wheel_rad_s)}, log_time=t_ns)

    def frame(self, t_ns: int, arbitration_id: int, extended: bool, data: bytes,
              sender: str) -> None:
        """One raw CAN frame seen on the bus."""
        self._can.log({"id": arbitration_id, "extended": extended, "dlc": len(data),
                       "data": data.hex(), "sender": sender}, log_time=t_ns)

    def close(self) -> None:
        """Finish the file (its summary and index) and stop the server; safe to call twice."""
        try:
            if self._writer is not None:
                self._writer.close()
        finally:
            if self._server is not None:
                self._server.stop()
                self._server = None


def reference_of(tables: Any) -> dict[str, Sequence[float]]:
    """The reference and gain columns a :class:`Recording` needs, as lists of Python floats."""
    return {name: tables.column(name).astype(float).tolist()
            for name in ("x_m", "y_m", "phi_rad", "k1_1_s", "k2_1_s", "k3_1_s")}
