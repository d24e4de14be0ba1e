"""The layering rules of docs/architecture.md, checked on the source and on what Python imports.

A Raspberry Pi loads baked tables and needs none of the offline maths, the emulator or the
plotting library: importing the on-target path must not pull them in, whatever a later change
adds to a module's imports. The dependency between the firmware and the emulator runs one way:
no module of ``omr_fw`` imports ``hil``, not even inside a function (``omr-fw sim`` and ``tune``
reach the command line through entry points), and ``hil`` and ``bench`` use only public names
of the firmware, so that the firmware's internals can change without breaking them.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ON_TARGET = ("omr_fw.cli", "omr_fw.commands.run", "omr_fw.commands.safe_stop",
             "omr_fw.commands.host", "omr_fw.runtime.firmware", "omr_fw.tables",
             "omr_fw.controller", "omr_fw.busio", "omr_fw.doctor")
FORBIDDEN = ("omr_fw.trajectory", "omr_fw.gains", "omr_fw.bake", "hil", "matplotlib",
             "svgelements")


def test_the_on_target_path_loads_no_offline_maths_no_emulator_no_plots() -> None:
    code = ("import importlib, sys\n"
            f"for m in {ON_TARGET!r}: importlib.import_module(m)\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] == 'hil' or "
            f"any(m == f or m.startswith(f + '.') for f in {FORBIDDEN!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", f"the on-target path imports {out}"


# ----------------------------------------------------------------------------- the source
def _modules(top: str) -> Iterator[tuple[str, ast.Module]]:
    for path in sorted((ROOT / top).rglob("*.py")):
        yield str(path.relative_to(ROOT)), ast.parse(path.read_text(encoding="utf-8"))


def _imports(tree: ast.Module) -> Iterator[tuple[int, str, str | None]]:
    """(line, module, name) of every import anywhere in ``tree``; name None for ``import m``.

    ``importlib.import_module("m")`` and ``__import__("m")`` with a constant count as
    ``import m``: a lazy import by name is an import all the same.
    """
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for alias in node.names:
                yield node.lineno, node.module, alias.name
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name)
                       and node.func.id in ("import_module", "__import__")))):
            yield node.lineno, node.args[0].value, None


def _private(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def hil_imports_in_firmware() -> list[str]:
    """Every import of ``hil`` in the firmware package's source."""
    return [f"{where}:{line}: {module}" for where, tree in _modules("omr_fw")
            for line, module, _name in _imports(tree) if module.split(".")[0] == "hil"]


def private_imports(top: str, of: tuple[str, ...]) -> list[str]:
    """Imports in ``top`` of an underscore module or name of the packages ``of``."""
    found = []
    for where, tree in _modules(top):
        for line, module, name in _imports(tree):
            parts = module.split(".")
            if parts[0] not in of or parts[0] == top:
                continue
            if any(_private(p) for p in parts) or (name is not None and _private(name)):
                found.append(f"{where}:{line}: {module}" + (f" import {name}" if name else ""))
    return found


def test_the_firmware_package_never_imports_hil() -> None:
    assert hil_imports_in_firmware() == []


def test_hil_and_bench_use_only_public_firmware_names() -> None:
    assert private_imports("hil", ("omr_fw",)) == []
    assert private_imports("bench", ("omr_fw", "hil")) == []


def test_the_source_checks_see_what_they_look_for() -> None:
    """The AST walk finds a module-level, a function-level and a by-name import."""
    tree = ast.parse("import hil.sil\n"
                     "def f():\n    from hil import faults\n"
                     "    importlib.import_module('hil.plots')\n"
                     "    from omr_fw.commands._common import check_seed\n"
                     "    from omr_fw.commands.run import _StopRequest\n"
                     "    from omr_fw import __version__\n")
    found = [(module, name) for _line, module, name in _imports(tree)]
    assert ("hil.sil", None) in found
    assert ("hil", "faults") in found
    assert ("hil.plots", None) in found
    private = [(m, n) for m, n in found if any(_private(p) for p in m.split("."))
               or (n is not None and _private(n))]
    assert private == [("omr_fw.commands._common", "check_seed"),
                       ("omr_fw.commands.run", "_StopRequest")]


# ----------------------------------------------------------------------------- what loads
def _loaded_after(code: str, *, block_hil: bool = False) -> subprocess.CompletedProcess[str]:
    prelude = ""
    if block_hil:   # as on an installation without the emulator package
        prelude = ("import importlib.abc, sys\n"
                   "class NoHil(importlib.abc.MetaPathFinder):\n"
                   "    def find_spec(self, name, path=None, target=None):\n"
                   "        if name == 'hil' or name.startswith('hil.'):\n"
                   "            raise ModuleNotFoundError(f\"No module named '{name}'\", "
                   "name=name)\n"
                   "sys.meta_path.insert(0, NoHil())\n")
    return subprocess.run([sys.executable, "-c", prelude + code], capture_output=True,
                          text=True, check=False, cwd=ROOT)


def _hil_modules_after(argv: list[str]) -> list[str]:
    proc = _loaded_after("import sys\nfrom omr_fw.cli import build_parser\n"
                         f"build_parser({argv!r})\n"
                         "print(sorted(m for m in sys.modules if m.split('.')[0] == 'hil'))")
    assert proc.returncode == 0, proc.stderr
    return list(ast.literal_eval(proc.stdout.strip()))


def test_a_firmware_command_loads_no_emulator_and_sim_loads_only_its_own_module() -> None:
    assert _hil_modules_after(["run", "--help"]) == []
    assert _hil_modules_after(["--debug", "doctor"]) == []
    sim = _hil_modules_after(["sim", "--json"])
    assert "hil.fw_commands.sim" in sim
    assert "hil.fw_commands.tune" not in sim
    assert "hil.sil" not in sim                   # the harness loads when the command runs


def test_help_lists_the_entry_point_commands() -> None:
    proc = _loaded_after("from omr_fw.cli import main\nmain(['--help'])")
    assert proc.returncode == 0, proc.stderr
    assert "simulate the mission" in proc.stdout
    assert "sweep ζ, g" in proc.stdout


def test_sim_without_the_emulator_is_one_error_line_naming_what_is_missing() -> None:
    proc = _loaded_after("import sys\nfrom omr_fw.cli import main\n"
                         "sys.exit(main(['sim', '--design', 'paper', '--json']))",
                         block_hil=True)
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert line == ("error: cannot load hil.fw_commands.sim (No module named 'hil'); it comes "
                    "with omr-fw: reinstall omr-fw (pip install . in a checkout of it), "
                    "omr-fw sim")


def test_without_the_emulator_the_firmware_commands_still_work_and_help_says_why() -> None:
    proc = _loaded_after("from omr_fw.cli import main\nmain(['--help'])", block_hil=True)
    assert proc.returncode == 0, proc.stderr
    assert "unavailable: cannot load hil.fw_commands.sim" in " ".join(proc.stdout.split())
    proc = _loaded_after("import sys\nfrom omr_fw.cli import main\n"
                         "sys.exit(main(['config', 'show']))", block_hil=True)
    assert proc.returncode == 0, proc.stderr


def test_a_declared_command_cannot_take_a_firmware_commands_name(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import EntryPoint

    from omr_fw import cli

    fake = {"run": EntryPoint("run", "no_such_package.run", cli.COMMAND_GROUP),
            "sim": EntryPoint("sim", "no_such_package.sim", cli.COMMAND_GROUP)}
    monkeypatch.setattr(cli, "plugin_commands", lambda: fake)
    with pytest.raises(SystemExit) as done:
        cli.main(["run", "--help"])                 # the firmware's run, never loaded from it
    assert done.value.code == 0
    assert "--tables" in capsys.readouterr().out
    assert cli.main(["sim", "--json"]) == 1         # the declared sim cannot load: one line
    err = capsys.readouterr().err.splitlines()
    assert err == [("error: cannot load no_such_package.sim (No module named 'no_such_package'); "
                    "reinstall the package that declares it, omr-fw sim")]
