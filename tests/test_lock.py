"""The lock (``requirements/lock.txt``): complete, consistent with ``pyproject.toml``, and
checked by the test command (``scripts/lock.py check``)."""

import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.version import Version

REPO = Path(__file__).resolve().parent.parent


def _pins(path: Path) -> dict[str, list[tuple[Version, str]]]:
    """name -> [(version, marker text)] of a compiled requirements file."""
    pins: dict[str, list[tuple[Version, str]]] = {}
    for line in path.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.-]+)==([^\s;]+)\s*(?:;\s*([^\\]+?))?\s*\\?$", line)
        if m:
            name = m.group(1).lower().replace("_", "-")
            pins.setdefault(name, []).append((Version(m.group(2)), (m.group(3) or "").strip()))
    return pins


def test_every_requirement_is_pinned_with_hashes_within_its_range():
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())
    wanted = [*meta["build-system"]["requires"], *meta["project"]["dependencies"],
              *meta["project"]["optional-dependencies"]["test"]]
    lock = REPO / "requirements" / "lock.txt"
    pins = _pins(lock)
    for spec in wanted:
        req = Requirement(spec)
        name = req.name.lower().replace("_", "-")
        assert name in pins, f"{name} is not in the lock"
        for version, _marker in pins[name]:
            assert version in req.specifier, f"{name}=={version} outside {req.specifier}"
    text = lock.read_text()
    # every pin carries at least one hash (pip --require-hashes refuses one without)
    blocks = re.split(r"\n(?=[A-Za-z0-9])", text.split("\n", 3)[3])
    for b in blocks:
        if "==" in b.splitlines()[0]:
            assert "--hash=sha256:" in b, b.splitlines()[0]


def test_installed_versions_are_the_locked_ones():
    from importlib.metadata import version

    pins = _pins(REPO / "requirements" / "lock.txt")
    for name in ("numpy", "scipy", "mypy", "ruff", "pytest", "rerun-sdk", "python-can"):
        assert any(Version(version(name)) == v for v, _ in pins[name]), name


def test_check_passes_and_fails_in_one_line_when_pyproject_changes(tmp_path):
    for rel in ("pyproject.toml", "scripts/lock.py", "requirements/lock.txt",
                "requirements/vm.txt"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / rel, tmp_path / rel)
    check = [sys.executable, str(tmp_path / "scripts" / "lock.py"), "check"]
    ok = subprocess.run(check, capture_output=True, text=True, check=False)
    assert ok.returncode == 0, ok.stderr
    py = tmp_path / "pyproject.toml"
    py.write_text(py.read_text().replace('"tqdm>=4.66",', '"tqdm>=4.66",\n    "rich>=13",'))
    bad = subprocess.run(check, capture_output=True, text=True, check=False)
    assert bad.returncode == 1
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "requirements/lock.txt does not match pyproject.toml" in lines[0]
    assert "run `python3 scripts/lock.py refresh`" in lines[0]
