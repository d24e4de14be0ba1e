"""One bad-input run: a command line of ``omr-fw`` or ``omr-hil`` in a bounded child process.

The child gets an address-space limit (:data:`MEMORY_LIMIT_BYTES`), a file-size limit, no core
dumps and a wall-clock timeout (:data:`TIMEOUT_S`), so that a reader that slurps
``/dev/zero`` ends in a MemoryError (seen, and a failure) instead of swapping the machine, and
one that blocks on a FIFO ends in the timeout (a failure) instead of hanging the review. The
promise checked (README, "Errors are interface"): the run ends with exactly one ``error:`` line
on stderr, as its last line, and a positive exit status; no traceback anywhere.
"""

from __future__ import annotations

import os
import resource
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

#: Address space of a child [bytes]: numpy, cantools and python-can need about 0.5 GB of it.
MEMORY_LIMIT_BYTES = 2 << 30
#: Largest file a child may write [bytes].
FILE_LIMIT_BYTES = 64 << 20
#: Wall-clock bound of one child [s]: an error comes within a second or two; the bound only
#: ends a hang on a machine shared with other work (a whole mission simulates in about 5 s).
TIMEOUT_S = 20.0

_ENTRY = {"omr-fw": "omr_fw.cli", "omr-hil": "hil.cli"}


def _limit() -> None:
    """In the child, before exec: memory, file size and core limits."""
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_LIMIT_BYTES, FILE_LIMIT_BYTES))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))


def argv_of(tool: str, args: list[str]) -> list[str]:
    """The argv that runs ``tool`` (``omr-fw``/``omr-hil``) of this interpreter's install."""
    script = Path(sys.executable).with_name(tool)
    if script.exists():
        return [str(script), *args]
    code = f"import sys; from {_ENTRY[tool]} import main; raise SystemExit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, *args]


def shell_line(tool: str, args: list[str]) -> str:
    """The command as a user would type it."""
    return shlex.join([tool, *args])


@dataclass
class ChildResult:
    """What one child did."""

    returncode: int | None
    stdout: str
    stderr: str
    timed_out: bool


def run_child(tool: str, args: list[str], cwd: Path, timeout_s: float = TIMEOUT_S
              ) -> ChildResult:
    """Run one command line under the limits; never raises for what the child does."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMR_FW_CONFIG", "OMR_FW_TABLES")}
    env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1",
               MPLBACKEND="Agg")
    try:
        proc = subprocess.run(argv_of(tool, args), cwd=cwd, env=env, capture_output=True,  # noqa: S603
                              timeout=timeout_s, preexec_fn=_limit, check=False,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        def text(b: bytes | str | None) -> str:
            return b.decode(errors="replace") if isinstance(b, bytes) else (b or "")
        return ChildResult(None, text(exc.stdout), text(exc.stderr), timed_out=True)
    return ChildResult(proc.returncode, proc.stdout.decode(errors="replace"),
                       proc.stderr.decode(errors="replace"), timed_out=False)


def judge_error_run(res: ChildResult) -> str:
    """Why a run does not keep the promise ("" when it does)."""
    if res.timed_out:
        return "no exit within the timeout (a hang)"
    both = res.stdout + res.stderr
    if "Traceback (most recent call last)" in both:
        last = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
        return f"a traceback ({last[-1].strip() if last else '?'})"
    for marker in ("MemoryError", "RecursionError", "OverflowError"):
        if marker in both:
            return f"{marker} in the output"
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    if res.returncode is None or res.returncode <= 0:
        tail = lines[-1][:160] if lines else "(empty)"
        return f"exit status {res.returncode} (expected a positive one), stderr {tail!r}"
    if len(errors) != 1:
        return f"{len(errors)} error: lines on stderr (expected one): {lines[-3:]!r}"
    if lines[-1] != errors[0]:
        return f"the error: line is not the last line of stderr: {lines[-1][:160]!r}"
    return ""
