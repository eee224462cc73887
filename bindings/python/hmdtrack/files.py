# SPDX-License-Identifier: Apache-2.0
"""Outputs made whole or not at all: built beside their place and renamed into it once complete."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def folder_built_beside(out: str | Path) -> Iterator[Path]:
    """A new, empty folder beside `out` (`.OUT.partial-XXXXXXXX`, made with the permissions `mkdir` would give) to
    build `out` in: renamed to `out` when the block ends, removed when it raises, so that a failed or interrupted
    build leaves nothing at `out`, and two builds of one `out` at once never write into each other's files. An `out`
    that is there by then (not an empty folder: rename(2) replaces one) refuses the rename with FileExistsError.
    A build killed outright leaves its hidden folder, which no later build reuses. The caller refuses an `out` that
    exists before it starts, as its command's rule is."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    folder.chmod(0o777 & ~umask)  # mkdtemp's folder is the owner's alone
    try:
        yield folder
        try:
            folder.rename(out)
        except OSError as e:
            if out.exists():  # another build got there first
                raise FileExistsError(f"{out}: already exists; refusing to overwrite it") from e
            raise
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def write_text_whole(path: str | Path, text: str) -> None:
    """`text` into a file beside `path`, renamed over it once written: a reader never finds half a file there."""
    path = Path(path)
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        partial.write_text(text, encoding="utf-8")
        os.replace(partial, path)
    except OSError as e:  # said of `path`, the file the caller asked for
        partial.unlink(missing_ok=True)
        raise OSError(e.errno, e.strerror, str(path)) from e
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
