"""Files morphik writes and reads: its one cache directory, the one atomic write, and where the package is.

`cache_dir()` is the only place that decides where cached data lives (the zoo's arrays, composite URDFs,
fine-tuned weights): `$MORPHIK_CACHE_DIR` when set, else the user's cache directory from platformdirs
(`~/.cache/morphik` on Linux). `atomic_write` writes through a temporary file in the target's folder and
`os.replace`, so a reader never sees a half-written file and concurrent writers of the same content are safe.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Union

__all__ = ["CACHE_ENV", "PACKAGE_DIR", "cache_dir", "atomic_write", "atomic_torch_save", "atomic_write_text"]

CACHE_ENV = "MORPHIK_CACHE_DIR"
"""Environment variable overriding morphik's cache directory."""
PACKAGE_DIR = Path(__file__).resolve().parent
"""The `morphik` package folder (in a checkout `python/morphik`, so the repository is `PACKAGE_DIR.parents[1]`):
what files shipped beside the code are found from, whichever subpackage asks."""


def cache_dir(*parts: str) -> Path:
    """morphik's cache directory, or a path inside it (`cache_dir("finetuned")`); not created here.

    Returns `$MORPHIK_CACHE_DIR` (user home expanded) when set, else `platformdirs.user_cache_dir("morphik")`.
    """
    env = os.environ.get(CACHE_ENV)
    if env:
        root = Path(env).expanduser()
    else:
        import platformdirs

        root = Path(platformdirs.user_cache_dir("morphik"))
    return root.joinpath(*parts)


def atomic_write(path: Union[str, os.PathLike], write: Callable[[str], Any], mode: int = 0o644) -> Path:
    """Create `path` atomically: `write(tmp)` fills a temporary file next to it, which then replaces `path`.

    The temporary name keeps the target's suffix (`np.savez` appends ".npz" otherwise). Parent folders are
    created. On any error the temporary file is removed and `path` is left as it was. Returns `path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def atomic_torch_save(obj: Any, path: Union[str, os.PathLike]) -> Path:
    """`torch.save(obj, path)` through `atomic_write`."""
    import torch

    return atomic_write(path, lambda tmp: torch.save(obj, tmp))


def atomic_write_text(path: Union[str, os.PathLike], text: str) -> Path:
    """Write a text file (UTF-8) through `atomic_write`."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
