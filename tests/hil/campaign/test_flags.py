"""Where campaign runs and tune points execute when ``--workers`` is or is not given."""

from __future__ import annotations

import io

import pytest

from hil.campaign import flags
from omr_fw.errors import UsageError


def test_without_dask_the_default_runs_in_this_process_and_says_so(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(flags, "dask_installed", lambda: False)
    out = io.StringIO()
    assert flags.resolve_workers(None, None, "point", out) == 0
    assert "Dask is not installed" in out.getvalue()
    assert "every point runs in this process" in out.getvalue()


def test_with_dask_the_default_is_its_local_workers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(flags, "dask_installed", lambda: True)
    out = io.StringIO()
    assert flags.resolve_workers(None, None, "run", out) == flags.DEFAULT_WORKERS
    assert out.getvalue() == ""


def test_a_given_count_is_kept_and_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(flags, "dask_installed", lambda: False)
    assert flags.resolve_workers(3, None, "run", io.StringIO()) == 3
    assert flags.resolve_workers(0, None, "run", io.StringIO()) == 0
    with pytest.raises(UsageError, match="0 to 256 workers"):
        flags.resolve_workers(-1, None, "run", io.StringIO())


def test_an_explicit_worker_count_without_dask_is_a_named_error(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_dask(name: str, *args: object, **kwargs: object) -> object:
        if name.startswith(("hil.campaign.dask_executor", "distributed", "dask")):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(UsageError, match=r"omr-fw\[campaign\]"):
        flags.make_executor(2, None)
