"""The layering of the package: no folder imports a layer above it, and nothing real
imports the simulated stand-ins in drivers/sim/.

Static: every ``import`` / ``from … import`` of every module, top-level or inside a function,
is resolved to a ``wmrtrack.*`` module and checked against the rules. Dynamic: importing the
real modules in a fresh interpreter loads nothing of drivers/sim/ (this catches what a static
walk cannot see, such as an import done by a module the real one imports).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "calibration", "control", "drivers", "vision")
SIM = "wmrtrack.drivers.sim"

# app modules that are the sim mode (its glue and its command) or the emulator, and may
# import drivers/sim/ anywhere
APP_SIM_MODULES = ("wmrtrack.app.sim", "wmrtrack.app.commands.sim", "wmrtrack.app.commands.emulate")
# app modules whose `--camera synthetic` branches may import drivers/sim/ inside a function
APP_SYNTHETIC_BRANCHES = ("wmrtrack.app.commands.run", "wmrtrack.app.commands.calibrate")


@dataclass(frozen=True)
class Import:
    importer: str  # dotted module name
    target: str  # dotted module name imported
    local: bool  # inside a function body
    line: int


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return "wmrtrack." + ".".join(parts)


def _project_files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _imports(path: Path) -> list[Import]:
    name = _module_name(path)
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[Import] = []

    def visit(node: ast.AST, local: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.Import):
                for alias in child.names:
                    found.append(Import(name, alias.name, local, child.lineno))
            elif isinstance(child, ast.ImportFrom):
                if child.level:  # relative: resolve against this module's package
                    base = name.split(".")
                    package = base if path.name == "__init__.py" else base[:-1]
                    package = package[: len(package) - child.level + 1]
                    module = ".".join(package + ([child.module] if child.module else []))
                else:
                    module = child.module or ""
                # `from wmrtrack.app import viz` imports the module wmrtrack.app.viz
                for alias in child.names:
                    found.append(Import(name, f"{module}.{alias.name}", local, child.lineno))
            visit(child, inner)

    visit(tree, False)
    return [i for i in found if i.target.startswith("wmrtrack.")]


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def violation(imp: Import) -> str | None:
    """Why this import breaks the layering, or None when it is allowed."""
    src, dst = imp.importer, imp.target
    layer = src.split(".")[1]
    if layer == "control" and not _within(dst, "wmrtrack.control"):
        return "control/ imports nothing of the project's other folders"
    if layer in ("vision", "calibration") and (
        _within(dst, "wmrtrack.app") or _within(dst, "wmrtrack.drivers")
    ):
        return f"{layer}/ imports no app/ or drivers/"
    if layer == "calibration" and _within(dst, "wmrtrack.vision"):
        return "calibration/ sits below vision/"
    if layer == "drivers":
        if _within(dst, "wmrtrack.app") or _within(dst, "wmrtrack.vision"):
            return "drivers/ imports no app/ or vision/"
        if _within(dst, SIM) and not _within(src, SIM):
            return "nothing real imports drivers/sim/"
    if layer == "app" and _within(dst, SIM):
        if any(_within(src, m) for m in APP_SIM_MODULES):
            return None
        if imp.local and src in APP_SYNTHETIC_BRANCHES:
            return None
        return "in app/, only the sim mode and emulate import drivers/sim/"
    return None


def test_every_project_import_respects_the_layers() -> None:
    files = _project_files()
    assert len(files) > 60  # the walk found the package, not an empty folder
    broken = [
        f"{i.importer}:{i.line} imports {i.target}: {why}"
        for f in files
        for i in _imports(f)
        if (why := violation(i))
    ]
    assert not broken, "\n".join(broken)


@pytest.mark.parametrize(
    ("imp", "allowed"),
    [
        (Import("wmrtrack.control.laws", "wmrtrack.vision.marker", False, 1), False),
        (Import("wmrtrack.vision.marker", "wmrtrack.drivers.camera", True, 1), False),
        (Import("wmrtrack.calibration.camera", "wmrtrack.app.config", False, 1), False),
        (Import("wmrtrack.drivers.camera", "wmrtrack.drivers.sim.plant", True, 1), False),
        (
            Import("wmrtrack.drivers.sim.synthetic_camera", "wmrtrack.vision.marker", False, 1),
            False,
        ),
        (Import("wmrtrack.app.loop", "wmrtrack.drivers.sim.plant", True, 1), False),
        (Import("wmrtrack.app.commands.run", "wmrtrack.drivers.sim.plant", False, 1), False),
        (Import("wmrtrack.app.commands.run", "wmrtrack.drivers.sim.plant", True, 1), True),
        (Import("wmrtrack.app.sim.loop", "wmrtrack.drivers.sim.plant", False, 1), True),
        (Import("wmrtrack.drivers.sim.plant", "wmrtrack.control.laws", False, 1), True),
        (Import("wmrtrack.vision.marker", "wmrtrack.calibration.camera", False, 1), True),
    ],
)
def test_the_rules_catch_an_upward_import(imp: Import, allowed: bool) -> None:
    assert (violation(imp) is None) == allowed


def test_real_modules_load_nothing_simulated() -> None:
    """Importing every real module (drivers/ outside sim/, app/ outside the sim mode and the
    emulator, vision/, calibration/, control/) pulls in no module of drivers/sim/."""
    real = [
        _module_name(p)
        for p in _project_files()
        if not _within(_module_name(p), SIM)
        and not any(_within(_module_name(p), m) for m in APP_SIM_MODULES)
    ]
    assert "wmrtrack.app.commands.run" in real and "wmrtrack.drivers.serial_link" in real
    code = (
        "import importlib, sys\n"
        f"for m in {real!r}: importlib.import_module(m)\n"
        f"print('\\n'.join(m for m in sys.modules if m.startswith({SIM!r})))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "", f"real modules loaded: {out.stdout.split()}"
