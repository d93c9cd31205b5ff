"""Directories written whole or not at all, with a manifest of their files' sizes and SHA-256
hashes (checkpoints, the cache of models converted from GGUF files).

A directory is written into a temporary sibling and renamed into place, so a crash never
leaves a half-written one that looks complete; its ``manifest.json`` lets a reader check
that no file is missing, truncated or altered since. Nothing here knows what the files are.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

MANIFEST_NAME = "manifest.json"


def sha256_file(path: str | os.PathLike) -> str:
    """The hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_atomic_dir(final: str | os.PathLike, write: Callable[[Path], None], *,
                     unlisted: Iterable[str] = (), replace: bool = True) -> Path:
    """Call ``write(tmpdir)``, list every file it wrote in ``tmpdir/manifest.json`` (size and
    SHA-256; ``unlisted``: paths relative to the directory left out, e.g. documentation that
    may change later), then move tmpdir into place, replacing ``final``. With ``replace=False``
    (a cache whose path names its content) a ``final`` that exists is kept and tmpdir dropped:
    another process may be reading it."""
    final = Path(final)
    skip = {Path(p) for p in unlisted}
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
    try:
        write(tmp)
        files = sorted(p for p in tmp.rglob("*") if p.is_file())
        manifest = {str(p.relative_to(tmp)): {"size": p.stat().st_size, "sha256": sha256_file(p)}
                    for p in files if p.relative_to(tmp) not in skip}
        (tmp / MANIFEST_NAME).write_text(json.dumps(manifest, indent=1))
        for p in [*files, tmp / MANIFEST_NAME]:
            with open(p, "rb") as f:
                os.fsync(f.fileno())
        if final.exists() and not replace:
            shutil.rmtree(tmp, ignore_errors=True)
            return final
        old = None
        if final.exists():
            old = final.with_name(f".{final.name}.old-{os.getpid()}")
            final.rename(old)
        tmp.rename(final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final
