"""Signals around a host tool's stop frames (omr_fw.runtime.signals.signals_ignored)."""

from __future__ import annotations

import os
import signal
import threading
from types import FrameType

import pytest

from omr_fw.runtime.signals import signals_ignored, signals_interrupt


def test_the_signals_are_ignored_in_the_block_and_their_handlers_back_after() -> None:
    seen: list[int] = []

    def handler(signum: int, _frame: FrameType | None) -> None:
        seen.append(signum)

    old = signal.signal(signal.SIGUSR1, handler)
    try:
        with signals_ignored((signal.SIGUSR1,)):
            os.kill(os.getpid(), signal.SIGUSR1)
            assert signal.getsignal(signal.SIGUSR1) == signal.SIG_IGN
        assert seen == []                           # ignored, not deferred
        assert signal.getsignal(signal.SIGUSR1) is handler
        os.kill(os.getpid(), signal.SIGUSR1)
        assert seen == [signal.SIGUSR1]
    finally:
        signal.signal(signal.SIGUSR1, old)


def test_outside_the_main_thread_the_block_simply_runs() -> None:
    ran: list[bool] = []

    def body() -> None:
        with signals_ignored((signal.SIGUSR1,)):
            ran.append(True)

    t = threading.Thread(target=body)
    t.start()
    t.join(5.0)
    assert ran == [True]


def test_the_signals_interrupt_the_block_as_ctrl_c_does_and_their_handlers_come_back() -> None:
    old = signal.signal(signal.SIGUSR1, signal.SIG_IGN)
    try:
        with signals_interrupt((signal.SIGUSR1,)), pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGUSR1)   # handled before kill returns to Python
        assert signal.getsignal(signal.SIGUSR1) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGUSR1, old)
