"""Where bus-side faults act: the firmware's bus with faults in the way, and a third node."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

import can

if TYPE_CHECKING:
    from hil.faults.effects import Effect


class FaultBus(can.BusABC):
    """The firmware's bus with faults in the way: direction-aware, counting what it changes.

    Receive side: active rx effects may drop or replace each frame (``rx_dropped``). Send side:
    active tx effects may raise (``send_raised``), drop (``tx_dropped``), hold (frames in
    flight, released later: :meth:`begin_tick` / :meth:`end_tick`) or add frames
    (``tx_added``). Every frame the firmware sent is forwarded, dropped or still held:
    ``sent_by_firmware == forwarded + tx_dropped + held − tx_added``.
    """

    def __init__(self, inner: can.BusABC) -> None:
        """Wrap ``inner`` (the firmware's side of the virtual bus)."""
        super().__init__(channel=inner.channel_info)
        self._inner = inner
        self.channel_info = inner.channel_info
        self.rx_effects: list[Effect] = []
        self.tx_effects: list[Effect] = []
        self.sent_by_firmware = 0
        self.forwarded = 0
        self.rx_dropped = 0
        self.tx_dropped = 0
        self.tx_added = 0
        self.send_raised = 0
        self._delayed: deque[tuple[int, can.Message]] = deque()
        self._after: deque[tuple[int, can.Message]] = deque()
        self.tick = 0
        self.t_ns = 0

    # -- what the SIL calls
    def begin_tick(self, tick: int, t_ns: int) -> None:
        """Start of tick ``tick`` at ``t_ns``: release delayed frames now due."""
        self.tick = tick
        self.t_ns = t_ns
        delayed = self._delayed
        while delayed and delayed[0][0] <= t_ns:
            self._forward(delayed.popleft()[1])

    def end_tick(self) -> None:
        """After the firmware's tick: release frames held until after this tick's."""
        after = self._after
        while after and after[0][0] <= self.tick:
            self._forward(after.popleft()[1])

    def flush(self) -> None:
        """Release everything held, in order (a queue that empties when its fault ends)."""
        while self._delayed:
            self._forward(self._delayed.popleft()[1])
        while self._after:
            self._forward(self._after.popleft()[1])

    @property
    def held(self) -> int:
        """Frames in flight (sent by the firmware, not yet on the bus)."""
        return len(self._delayed) + len(self._after)

    # -- what effects call
    def hold_until(self, t_ns: int, msg: can.Message) -> None:
        """Put a copy of ``msg`` on the bus at the first tick at or after ``t_ns``."""
        self._delayed.append((t_ns, _copy(msg)))

    def hold_after(self, tick: int, msg: can.Message) -> None:
        """Put a copy of ``msg`` on the bus after the firmware's frames of tick ``tick``."""
        self._after.append((tick, _copy(msg)))

    def add(self, msg: can.Message) -> None:
        """Put an extra frame on the bus now (a replay by the channel)."""
        self.tx_added += 1
        self._forward(msg)

    # -- can.BusABC
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame that survives the rx effects, for ``can.BusABC.recv`` to filter.

        python-can's hook direction: ``BusABC.recv`` owns the timeout loop and the
        ``can_filters`` of this bus; this only asks the inner bus. A frame an effect drops is
        counted (``rx_dropped``) and the next one read at once, so that ``recv(0)`` drains past
        dropped frames and returns None only when the inner bus is empty.
        """
        inner = self._inner
        if not self.rx_effects:         # no fault active: nothing to drop (every tick, hot)
            return inner.recv(timeout), False
        msg = inner.recv(timeout)
        while msg is not None:
            for effect in self.rx_effects:
                msg = effect.on_rx(msg)
                if msg is None:
                    break
            else:
                return msg, False
            self.rx_dropped += 1
            msg = inner.recv(0.0)
        return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Pass ``msg`` through the tx effects (raise, drop, hold, change) to the bus."""
        del timeout
        if not self.tx_effects:         # no fault active: count and forward (every frame, hot)
            self.sent_by_firmware += 1
            self.forwarded += 1
            self._inner.send(msg)
            return
        for effect in self.tx_effects:
            if effect.send_fails():
                self.send_raised += 1
                raise can.CanOperationError("injected send-error: No buffer space available "
                                            "[Error Code 105]")
        self.sent_by_firmware += 1
        out = msg
        for effect in self.tx_effects:
            changed = effect.on_tx(out)
            if changed is None:
                return
            out = changed
        self._forward(out)
        for effect in self.tx_effects:
            effect.after_tx(out)

    def _forward(self, msg: can.Message) -> None:
        self.forwarded += 1
        self._inner.send(msg)

    def shutdown(self) -> None:
        """Shut the inner bus down."""
        self._inner.shutdown()
        super().shutdown()


def _copy(msg: can.Message) -> can.Message:
    """A frame that later changes to the firmware's reused message cannot reach."""
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       data=bytes(msg.data), timestamp=msg.timestamp)


class InjectorNode:
    """A third node on the bus: sends garbage and replays; drains what it hears every tick."""

    def __init__(self, bus: can.BusABC) -> None:
        """``bus``: its own instance on the SIL's channel."""
        self.bus = bus
        self.effects: list[Effect] = []
        self.received = 0
        self.sent = 0

    def step(self) -> None:
        """Hear this tick's frames (replays react to them), then send what is due."""
        while (msg := self.bus.recv(0.0)) is not None:
            self.received += 1
            for effect in self.effects:
                effect.on_heard(msg)
        for effect in self.effects:
            effect.on_node_tick()

    def send(self, msg: can.Message) -> None:
        """Put a frame on the bus."""
        self.bus.send(msg)
        self.sent += 1
