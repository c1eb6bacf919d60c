"""Every `from wmrtrack.X import Y` in the code and the benchmarks names something that exists.

Function-local imports (the `--camera synthetic` branches, the benchmarks' optional parts)
run only when their branch does, so a renamed class breaks them silently: bench_latency's
synthetic-camera table imported a `FrameStats` removed weeks before, and crashed only at its
last table. This walks the source instead of running it."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("app", "calibration", "control", "drivers", "vision", "benchmarks", "scripts")


def _imports() -> list[tuple[str, int, str, str]]:
    found = []
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("wmrtrack"):
                    rel = str(path.relative_to(ROOT))
                    found += [(rel, node.lineno, node.module, a.name) for a in node.names]
    return found


IMPORTS = _imports()


def test_the_walk_finds_the_function_local_imports() -> None:
    assert len(IMPORTS) > 200
    assert any(f.startswith("benchmarks/") for f, *_ in IMPORTS)


@pytest.mark.parametrize("module", sorted({m for _, _, m, _ in IMPORTS}))
def test_every_imported_name_exists(module: str) -> None:
    mod = importlib.import_module(module)
    missing = [
        f"{f}:{line} imports {name}"
        for f, line, m, name in IMPORTS
        if m == module and name != "*" and not hasattr(mod, name)
    ]
    if missing:
        # a submodule imported by name (from wmrtrack.app import commands) is not an attribute
        # until imported
        still = []
        for item in missing:
            name = item.rsplit(" ", 1)[1]
            try:
                importlib.import_module(f"{module}.{name}")
            except ImportError:
                still.append(item)
        missing = still
    assert not missing, f"{module} has no " + "; ".join(missing)


def test_building_the_command_line_leaves_identifys_fits_unimported() -> None:
    # every command pays for what the parser's modules import at start-up; identify's fits
    # import scipy.signal (about 0.6 s of a ~1.9 s `wmrtrack --version`), so they wait for it
    import subprocess
    import sys

    code = (
        "import sys; from wmrtrack.app.cli import build_parser; build_parser(); "
        "print(sorted(m for m in ('scipy.signal', 'wmrtrack.app.identify') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
