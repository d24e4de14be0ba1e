"""Which code made a figure: the commit of a git checkout, else the installed package's version.

A figure outlives the run that drew it; its title names the code so that two figures can be told
apart when the code changed between them. :func:`revision` never fails: without git, outside a
checkout or with a broken one it falls back to the package version, and to ``"unknown"`` when
even that cannot be read (the caller draws a figure either way).
"""

from __future__ import annotations

import shutil
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from omr_fw import __version__

#: The distribution whose version names an installed (not checked-out) copy.
DISTRIBUTION = "omr-fw"
#: Longest wait for ``git describe`` [s]: a figure is not worth a hung command.
GIT_TIMEOUT_S = 5.0
#: The source tree this package lives in: a checkout when it holds ``.git`` (a directory, or the
#: file of a worktree).
SOURCE_ROOT = Path(__file__).resolve().parent.parent


def revision(root: Path = SOURCE_ROOT) -> str:
    """``git describe --always --dirty`` of ``root`` when it is a checkout, else the version.

    Only ``root`` itself counts as a checkout: a package installed into site-packages of some
    other repository's virtual environment must not report that repository's commit.
    """
    return _revision(root.resolve())


@lru_cache(maxsize=8)
def _revision(root: Path) -> str:
    described = _git_describe(root) if (root / ".git").exists() else None
    return described if described else f"omr-fw {package_version()}"


def _git_describe(root: Path) -> str | None:
    """The description, or None when git is missing, fails, hangs or prints nothing."""
    git = shutil.which("git")
    if git is None:
        return None
    try:
        done = subprocess.run(  # noqa: S603 (fixed argv, no shell)
            [git, "-C", str(root), "describe", "--always", "--dirty"], capture_output=True,
            text=True, timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    text = done.stdout.strip()
    return text if done.returncode == 0 and text and "\n" not in text else None


def package_version() -> str:
    """The installed distribution's version; the package's own when not installed."""
    try:
        return metadata.version(DISTRIBUTION)
    except (metadata.PackageNotFoundError, ValueError, OSError):
        return __version__ or "unknown"


def figure_title(*, design: str, plant: str | None, rate_hz: float,
                 root: Path = SOURCE_ROOT) -> str:
    """The line every figure's title carries: design, plant, loop rate and code revision.

    ``plant`` None: a figure of the path alone (``omr-fw path show``), which no plant ran.
    """
    where = "no plant (path only)" if plant is None else f"plant {plant}"
    return f"{design} design, {where}, {rate_hz:g} Hz, {revision(root)}"
