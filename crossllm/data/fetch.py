"""Download CLANT from the public CrossT5 repository into a local cache.

The archive of the whole repository is fetched (GitHub serves no single
folder), only its CLANT/ folder is extracted, validated with `load_clant`,
and renamed into place, so an interrupted or broken download never leaves
a half-written cache entry behind.
"""

from __future__ import annotations

import os
import shutil
import tarfile
import tempfile
import urllib.error
import urllib.request
import zipfile
from pathlib import Path, PurePosixPath
from typing import IO

from .clant import load_clant
from .errors import DataError

DEFAULT_URL = "https://codeload.github.com/samsoneko/CrossT5/zip/refs/heads/main"
CLANT_DIRNAME = "CLANT"
ENV_DATA = "CROSSLLM_DATA"
ENV_CACHE = "CROSSLLM_CACHE"


def default_cache_dir() -> Path:
    """$CROSSLLM_CACHE, else ~/.cache/crossllm."""
    return Path(os.environ.get(ENV_CACHE) or Path.home() / ".cache" / "crossllm")


def fetch_clant(
    cache_dir: str | os.PathLike | None = None,
    url: str = DEFAULT_URL,
    timeout: float = 10,
    force: bool = False,
) -> Path:
    """Make sure <cache_dir>/CLANT holds a valid CLANT copy; returns its path.

    An existing valid copy is kept unless `force`. `url` may also be a
    file:// URL of a local zip or tar archive laid out like the repository
    (<top folder>/CLANT/...).
    """
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    target = cache / CLANT_DIRNAME
    if target.is_dir() and not force:
        try:
            load_clant(target)
            return target
        except DataError:
            pass  # broken copy: replace it below
    cache.mkdir(parents=True, exist_ok=True)
    # Work inside the cache dir so the final rename stays on one file system (atomic).
    with tempfile.TemporaryDirectory(prefix=".clant-", dir=cache) as tmp:
        archive = Path(tmp) / "archive"
        _download(url, archive, timeout)
        extracted = _extract_clant(archive, Path(tmp) / "extract")
        try:
            load_clant(extracted)
        except DataError as exc:
            raise DataError(f"the CLANT folder downloaded from {url} is invalid: {exc}") from None
        if target.exists():
            old = Path(tmp) / "old"
            os.replace(target, old)  # removed with the temporary directory
        os.replace(extracted, target)
    return target


def _download(url: str, dest: Path, timeout: float) -> None:
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response, open(dest, "wb") as out:
            shutil.copyfileobj(response, out)
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", exc)
        raise DataError(
            f"could not download CLANT from {url} ({reason}). Without network access, get the "
            f"CLANT folder of github.com/samsoneko/CrossT5 another way and pass --data DIR or set "
            f"{ENV_DATA}=DIR, or use --data synthetic."
        ) from None


def _extract_clant(archive: Path, dest: Path) -> Path:
    """Extract <top>/CLANT/** from a zip or tar archive into dest; returns dest/CLANT."""
    root = dest / CLANT_DIRNAME
    if zipfile.is_zipfile(archive):
        with zipfile.ZipFile(archive) as zf:
            for zinfo in zf.infolist():
                if not zinfo.is_dir() and (rel := _clant_relpath(zinfo.filename)) is not None:
                    with zf.open(zinfo) as src:
                        _copy(src, root / rel)
    elif tarfile.is_tarfile(archive):
        with tarfile.open(archive) as tf:
            for tinfo in tf.getmembers():
                if tinfo.isfile() and (rel := _clant_relpath(tinfo.name)) is not None:
                    tsrc = tf.extractfile(tinfo)
                    if tsrc is not None:  # always set for regular files
                        with tsrc:
                            _copy(tsrc, root / rel)
    else:
        raise DataError(f"downloaded file {archive} is neither a zip nor a tar archive")
    if not root.is_dir():
        raise DataError(f"archive has no {CLANT_DIRNAME}/ folder under its top-level folder")
    return root


def _copy(src: IO[bytes], out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as dst:
        shutil.copyfileobj(src, dst)


def _clant_relpath(name: str) -> PurePosixPath | None:
    """'CrossT5-main/CLANT/a/b.txt' -> 'a/b.txt'; None for other or unsafe members."""
    parts = PurePosixPath(name).parts
    if len(parts) < 3 or parts[1] != CLANT_DIRNAME or PurePosixPath(name).is_absolute():
        return None
    if any(p in ("..", "") for p in parts):  # never write outside dest
        return None
    return PurePosixPath(*parts[2:])
