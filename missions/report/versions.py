"""The version stamp every report ends with: Python, the packages the numbers depend on, the platform, the commit."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

from missions.report.document import Block, Heading, Table

#: The packages whose versions a report names (what its numbers and figures depend on).
PACKAGES = ("numpy", "scipy", "matplotlib", "pymavlink", "tqdm", "dscquad")


def _commit(repo: Path) -> str | None:
    """The checkout's short commit, marked when tracked files have local changes (None outside git)."""
    try:
        head = subprocess.run(
            ["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
        )
        dirty = subprocess.run(
            ["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + (" (with local changes)" if dirty.stdout.strip() else "")


def versions() -> list[tuple[str, str]]:
    """(component, version) rows: Python, :data:`PACKAGES`, the platform and, in a git checkout, the commit."""
    rows = [("python", f"{platform.python_version()} ({platform.python_implementation()})")]
    for pkg in PACKAGES:
        try:
            rows.append((pkg, importlib.metadata.version(pkg)))
        except importlib.metadata.PackageNotFoundError:
            rows.append((pkg, "not installed"))
    rows.append(("platform", f"{platform.platform()}, {os.cpu_count()} CPUs"))
    commit = _commit(Path(__file__).resolve().parents[1])
    if commit is not None:
        rows.append(("dscquad commit", commit))
    return rows


def software_blocks(level: int = 3) -> list[Block]:
    """The "Software" section: a heading and the :func:`versions` table."""
    return [Heading(level, "Software"), Table(["component", "version"], [list(r) for r in versions()])]
