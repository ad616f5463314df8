#!/usr/bin/env python3
"""The lock: exact versions, with hashes, of everything the README's commands install.

    python3 scripts/lock.py check      # exit 0 if the lock matches pyproject.toml, else 1
    python3 scripts/lock.py refresh    # re-resolve: newest versions pyproject.toml allows
    python3 scripts/lock.py refresh --keep  # resolve what changed, keep the others' versions

``requirements/lock.txt`` holds the runtime dependencies, the ``test`` extra and the build
system's requirements (``pip install --no-build-isolation -e .`` builds with the locked
setuptools), transitively; ``requirements/vm.txt`` holds the VM suite's virtme-ng. Both
are compiled by uv (``uv pip compile --universal --generate-hashes`` for Python 3.11 and
newer, on any platform) and installed by plain pip with ``--require-hashes``
(``scripts/venv``), so installing needs nothing but the Python that runs it.

Each file's first line records a SHA-256 of the requirements it was compiled from (the
relevant tables of ``pyproject.toml``). ``check`` recomputes it without asking the package
index: a change to a requirement in ``pyproject.toml`` without a refresh of the lock fails
the test command with one line saying how to refresh. After a refresh, run
``./scripts/test`` on the new lock before committing it (docs/testing.md).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PYPROJECT = REPO / "pyproject.toml"
LOCKS = {
    "lock.txt": "runtime, test extra and build requirements of pyproject.toml",
    "vm.txt": "virtme-ng for tests/vm/run-socketcan-tests",
}
# the VM suite's tool (tests/vm/run-socketcan-tests boots the guest with it)
VM_REQUIREMENTS = ["virtme-ng==1.42"]
# the uv that compiles the lock (refresh only; installing needs no uv)
UV_SPEC = "uv==0.13.15"
PYTHON_VERSION = "3.11"  # the oldest Python the project supports (requires-python)
MARK = "# inputs-sha256: "
REFRESH = "python3 scripts/lock.py refresh"


def inputs() -> dict[str, list[str]]:
    """The requirement lines each lock file is compiled from."""
    meta = tomllib.loads(PYPROJECT.read_text())
    project = meta["project"]
    main = [
        *meta["build-system"]["requires"],
        *project["dependencies"],
        *project.get("optional-dependencies", {}).get("test", []),
    ]
    return {"lock.txt": main, "vm.txt": list(VM_REQUIREMENTS)}


def digest(lines: list[str], requires_python: str) -> str:
    payload = json.dumps({"requires-python": requires_python, "requirements": lines})
    return hashlib.sha256(payload.encode()).hexdigest()


def _requires_python() -> str:
    return str(tomllib.loads(PYPROJECT.read_text())["project"]["requires-python"])


def check() -> int:
    """0 when every lock file was compiled from today's pyproject.toml; else 1, one line."""
    rp = _requires_python()
    for name, lines in inputs().items():
        path = REPO / "requirements" / name
        if not path.exists():
            print(f"lock: requirements/{name} is missing; run `{REFRESH}`", file=sys.stderr)
            return 1
        first = path.read_text().splitlines()[:1]
        recorded = first[0][len(MARK):].strip() if first and first[0].startswith(MARK) else ""
        if recorded != digest(lines, rp):
            print(f"lock: requirements/{name} does not match pyproject.toml "
                  f"({LOCKS[name]} changed); run `{REFRESH}`, then ./scripts/test",
                  file=sys.stderr)
            return 1
    return 0


def refresh(keep: bool = False) -> int:
    """Compile each lock file anew with uv (installed into a temporary venv); ``keep``:
    the versions the lock holds stay where pyproject.toml still allows them (uv's
    preference for an existing output file), only what is new or no longer allowed is
    resolved."""
    rp = _requires_python()
    with tempfile.TemporaryDirectory(prefix="corrmeas-lock-") as tmp:
        venv = Path(tmp) / "uv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([venv / "bin" / "python", "-m", "pip", "install", "--quiet",
                        "--disable-pip-version-check", UV_SPEC], check=True)
        uv = venv / "bin" / "uv"
        (REPO / "requirements").mkdir(exist_ok=True)
        for name, lines in inputs().items():
            src = Path(tmp) / f"{name.removesuffix('.txt')}.in"
            src.write_text("\n".join(lines) + "\n")
            old = REPO / "requirements" / name
            dst = Path(tmp) / name
            if keep and old.exists():
                dst.write_text(old.read_text())
            subprocess.run(
                [uv, "pip", "compile", src.name, "--universal", "--generate-hashes",
                 "--python-version", PYTHON_VERSION, "--no-header", "--quiet",
                 "-o", dst.name, *(() if keep else ("--upgrade",))],
                check=True, capture_output=True, text=True, cwd=tmp)
            out = dst.read_text()
            header = (f"{MARK}{digest(lines, rp)}\n"
                      f"# {LOCKS[name]}: exact versions with hashes, compiled by "
                      f"{UV_SPEC.replace('==', ' ')} (`{REFRESH}`).\n"
                      "# Do not edit by hand; installed by scripts/venv with pip "
                      "--require-hashes.\n")
            (REPO / "requirements" / name).write_text(header + out)
            print(f"lock: wrote requirements/{name}")
    return 0


def main(argv: list[str]) -> int:
    if argv == ["check"]:
        return check()
    if argv in (["refresh"], ["refresh", "--keep"]):
        return refresh(keep=argv[1:] == ["--keep"])
    print("usage: python3 scripts/lock.py check|refresh [--keep]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
