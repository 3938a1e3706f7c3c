"""Writing result files, one way: each file is written to ``.<name>.tmp`` beside it and
renamed, so that a crash never leaves a half-written file looking complete, and one glob
(TEMP_GLOB) finds every leftover of an interrupted run."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

#: Every temporary file a writer here leaves while it writes.
TEMP_GLOB = ".*.tmp"


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """``write(tmp)`` fills a temporary file, which then replaces ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def atomic_write_bytes(path: Path, data: bytes) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode())


def save_npz(path: Path, result) -> Path:
    """A Result as ``t`` plus one array per signal (compressed npz)."""
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, t=result.t, **result.signals)
    return atomic_write(path, write)


def save_figure(fig, path: Path, dpi: int = 110) -> Path:
    """A matplotlib figure (format from the suffix), then closed."""
    import matplotlib.pyplot as plt

    def write(tmp: Path) -> None:
        fig.savefig(tmp, dpi=dpi, format=Path(path).suffix[1:])
    try:
        return atomic_write(path, write)
    finally:
        plt.close(fig)
