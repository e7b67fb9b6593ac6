"""Saving figures safely: matplotlib's Agg backend, a temp file in the target folder, then os.replace."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any


def save_png_atomic(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Write `fig` (a matplotlib Figure) to `path` as PNG without ever leaving a half-written file."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", prefix=f".{out.stem}.", dir=out.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; a figure is for everyone to read
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
