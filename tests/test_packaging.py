"""Every sub-package must be listed in pyproject: editable installs import unlisted folders
anyway, but the wheel would silently lack them."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOP_LEVEL = ("app", "calibration", "control", "drivers", "vision")


def _packages() -> tuple[list[str], dict[str, str]]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    return cfg["packages"], cfg["package-dir"]


def test_every_folder_with_init_is_a_listed_package() -> None:
    packages, package_dir = _packages()
    found = set()
    for top in TOP_LEVEL:
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT).as_posix()
            found.add("wmrtrack." + rel.replace("/", "."))
    missing = sorted(found - set(packages))
    assert not missing, f"add to [tool.setuptools] packages: {missing}"
    for name in packages:
        top = name.split(".")[1]
        assert package_dir.get(f"wmrtrack.{top}") == top, f"{name} not mapped in package-dir"


def test_listed_packages_exist_and_import() -> None:
    import importlib

    packages, _ = _packages()
    for name in packages:
        module = importlib.import_module(name)
        assert Path(module.__file__).resolve().is_relative_to(ROOT)


def test_version_flag_prints_the_project_version() -> None:
    import subprocess
    import sys

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    out = subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0
    assert out.stdout.strip() == f"wmrtrack {version}"
