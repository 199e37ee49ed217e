"""What ``pip install .`` puts into site-packages: only packages named for the project.

The folders keep their short names (``basestation/``, ``robot_agent/``, ``tools/``);
pyproject.toml's ``package-dir`` installs them as ``fleet_basestation``,
``fleet_robot_agent`` and ``fleet_tools``, so no generic top-level ``tools`` lands in
site-packages. Built for real: a wheel of a copy of the tracked tree (pip, setuptools).
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = {"fleet": "fleet", "fleet_basestation": "basestation", "fleet_robot_agent": "robot_agent", "fleet_tools": "tools"}


def _tracked() -> list[str]:
    out = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout: the tracked tree is unknown")
    return out.stdout.split()


@pytest.mark.slow
def test_the_wheel_holds_only_project_named_packages(tmp_path):
    src = tmp_path / "src"
    for f in _tracked():
        if (ROOT / f).is_file() and not f.startswith("logs/"):
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(tmp_path / "whl")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    (wheel,) = (tmp_path / "whl").glob("*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    dist_info = {t for t in top if t.endswith(".dist-info")}
    assert top - dist_info == set(FOLDERS), f"top-level names in the wheel: {sorted(top)}"
    # Every module of each folder is there, under its import name.
    for name, folder in FOLDERS.items():
        want = {f"{name}/{p.relative_to(ROOT / folder).as_posix()}" for p in (ROOT / folder).rglob("*.py") if "__pycache__" not in p.parts}
        missing = sorted(want - set(names))
        assert not missing, f"{folder}/ modules missing from the wheel: {missing[:10]}"
    # The fleet command's entry point is the renamed composition root.
    (ep,) = [n for n in names if n.endswith("entry_points.txt")]
    assert "fleet = fleet_tools.cli:main" in zipfile.ZipFile(wheel).read(ep).decode()


def test_no_module_imports_the_folder_names():
    """Code imports the installed names: ``import tools`` works only from the checkout's root."""
    bad = []
    for folder in ("fleet", "basestation", "robot_agent", "tools", "harness", "bench", "tests"):
        for p in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(p.read_text(), str(p))):
                mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
                bad += [f"{p.relative_to(ROOT)}:{node.lineno}: {m}" for m in mods if m.split(".")[0] in ("basestation", "robot_agent", "tools")]
    assert not bad, "imports of a folder name instead of its package name:\n" + "\n".join(bad)
