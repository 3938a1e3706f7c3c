"""Diagram drawing (Drake's GetGraphvizString + the ``dot`` program) and Meshcat replay."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Optional

from .scenario import Scenario


class GraphvizMissing(RuntimeError):
    """The ``dot`` program (Debian package graphviz) is not installed."""


def diagram_dot(s: Scenario, max_depth: int = 1) -> str:
    """The scenario's closed-loop Diagram as graphviz text (Drake's own rendering)."""
    from .diagram import build_diagram
    return build_diagram(s).diagram.GetGraphvizString(max_depth=max_depth)


def render_dot(dot_text: str, fmt: str = "svg") -> bytes:
    """Run graphviz ``dot`` on the text; raise GraphvizMissing if it is not installed."""
    exe = shutil.which("dot")
    if exe is None:
        raise GraphvizMissing("the graphviz 'dot' program is not installed "
                              "(apt-get install graphviz)")
    proc = subprocess.run([exe, f"-T{fmt}"], input=dot_text.encode(), capture_output=True,
                          check=False)
    if proc.returncode != 0:
        raise RuntimeError("dot failed: " + proc.stderr.decode(errors="replace")[:300])
    return proc.stdout


def write_diagram_files(s: Scenario, out_dir: Path) -> Optional[Path]:
    """Write diagram.dot and, when graphviz is installed, diagram.svg; return the svg path."""
    text = diagram_dot(s)
    _atomic(out_dir / "diagram.dot", text.encode())
    try:
        svg = render_dot(text, "svg")
    except GraphvizMissing:
        return None
    return _atomic(out_dir / "diagram.svg", svg)


def _atomic(path: Path, data: bytes) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    return path
