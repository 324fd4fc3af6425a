"""Atomic file writes: nothing a user produced (results, checkpoints, maps, shards) is ever half-written.

Every writer in the library goes through :func:`atomic_write`: the data goes to a temporary
file in the target's folder, is flushed and fsync'ed, then ``os.replace`` swaps it in.
:func:`content_sha256` is the one hash of a file's content (checkpoints, graphs, weights).
"""

from __future__ import annotations

import functools
import hashlib
import os
import stat
import tempfile
from pathlib import Path
from typing import Any, BinaryIO, Callable


def content_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's content, cached per path, size and modification time; ``OSError`` when it cannot be read."""
    stat_result = Path(path).stat()
    return _content_sha256(str(Path(path).resolve()), stat_result.st_size, stat_result.st_mtime_ns)


@functools.lru_cache(maxsize=256)
def _content_sha256(path: str, size: int, mtime_ns: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None], mode: int | None = None) -> Path:
    """Call ``write(stream)`` on a temp file next to ``path``, then rename it onto ``path``; returns the path.

    The file keeps the permissions of the file it replaces (0o644 for a new one, or ``mode``).
    On any error the temp file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        if mode is None:
            mode = stat.S_IMODE(path.stat().st_mode) if path.exists() else 0o644  # mkstemp makes 0600
        os.chmod(temp_name, mode)
        os.replace(temp_name, path)
    except BaseException:
        Path(temp_name).unlink(missing_ok=True)
        raise
    return path


def remove_stale_temp_files(folder: str | os.PathLike, targets: list[str] | None = None) -> list[Path]:
    """Delete the temp files (``.<name>.*.tmp``) a killed writer left in ``folder``; returns them.

    ``targets`` limits it to the temp files of those file names (for a folder other runs may be
    writing into); without it every temp file goes, so call it so only where no other writer is
    active (e.g. when a run that owns an output folder starts or resumes).
    """
    folder = Path(folder)
    patterns = [".*.tmp"] if targets is None else [f".{name}.*.tmp" for name in targets]
    stale = sorted({p for pattern in patterns for p in folder.glob(pattern)}) if folder.is_dir() else []
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda stream: stream.write(data))


def atomic_save_figure_png(fig: Any, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Write a matplotlib figure as a PNG atomically (folders created), then close it; returns the path."""
    import matplotlib.pyplot as plt

    out = atomic_write(path, lambda stream: fig.savefig(stream, format="png", dpi=dpi))
    plt.close(fig)
    return out
