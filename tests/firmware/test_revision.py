"""The revision every figure's title names: a checkout's commit, else the package version.

Checkouts are made here with git in a temporary directory, so the answers are known; the
fallbacks are the cases a Raspberry Pi install meets (no checkout, no git, a broken ``.git``).
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import pytest

from omr_fw import __version__, revision
from omr_fw.revision import figure_title, package_version

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


@pytest.fixture(autouse=True)
def fresh_cache() -> Iterator[None]:
    """Each test asks afresh (the answer is cached per process)."""
    revision._revision.cache_clear()
    yield
    revision._revision.cache_clear()


#: A committer and no signing, whatever the machine's git configuration says.
IDENTITY = ("-c", "user.name=t", "-c", "user.email=t@example.invalid", "-c",
            "commit.gpgsign=false", "-c", "tag.gpgsign=false")


def git(root: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(root), *IDENTITY, *args], capture_output=True,
                          text=True, check=True).stdout.strip()


@pytest.fixture
def checkout(tmp_path: Path) -> Path:
    root = tmp_path / "src"
    root.mkdir()
    git(root, "init", "-q")
    (root / "a.txt").write_text("a\n")
    git(root, "add", "a.txt")
    git(root, "commit", "-q", "-m", "one")
    return root


@needs_git
def test_a_checkout_names_its_commit_and_whether_it_is_dirty(checkout: Path) -> None:
    head = git(checkout, "rev-parse", "--short", "HEAD")
    assert revision.revision(checkout) == head
    (checkout / "a.txt").write_text("changed\n")
    revision._revision.cache_clear()
    assert revision.revision(checkout) == f"{head}-dirty"


@needs_git
def test_a_tag_is_described(checkout: Path) -> None:
    git(checkout, "tag", "-a", "v9.9", "-m", "release")
    assert revision.revision(checkout) == "v9.9"


def test_outside_a_checkout_it_is_the_package_version(tmp_path: Path) -> None:
    assert revision.revision(tmp_path) == f"omr-fw {package_version()}"


@needs_git
def test_a_checkout_inside_another_repository_is_not_that_repository(checkout: Path) -> None:
    # A package installed into a virtual environment that lives in some other repository.
    inner = checkout / "venv" / "site-packages"
    inner.mkdir(parents=True)
    assert revision.revision(inner) == f"omr-fw {package_version()}"


def test_without_git_it_is_the_package_version(checkout: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert revision.revision(checkout) == f"omr-fw {package_version()}"


def test_a_broken_checkout_is_the_package_version(tmp_path: Path) -> None:
    (tmp_path / ".git").write_text("gitdir: /nonexistent/worktree\n")
    assert revision.revision(tmp_path) == f"omr-fw {package_version()}"


def test_a_git_that_cannot_run_is_the_package_version(checkout: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(*args: object, **kwargs: object) -> None:
        raise OSError("exec format error")

    monkeypatch.setattr(subprocess, "run", fail)
    assert revision.revision(checkout) == f"omr-fw {package_version()}"


def test_a_git_that_hangs_is_the_package_version(checkout: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    def hang(*args: object, **kwargs: object) -> None:
        raise subprocess.TimeoutExpired("git", revision.GIT_TIMEOUT_S)

    monkeypatch.setattr(subprocess, "run", hang)
    assert revision.revision(checkout) == f"omr-fw {package_version()}"


def test_without_the_distribution_it_is_the_packages_own_version(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def missing(name: str) -> str:
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "version", missing)
    assert package_version() == __version__


def test_the_title_names_design_plant_rate_and_revision(tmp_path: Path) -> None:
    title = figure_title(design="improved", plant="default", rate_hz=100.0, root=tmp_path)
    assert title == f"improved design, plant default, 100 Hz, omr-fw {package_version()}"
    path_only = figure_title(design="paper", plant=None, rate_hz=10.0, root=tmp_path)
    assert path_only == f"paper design, no plant (path only), 10 Hz, omr-fw {package_version()}"
