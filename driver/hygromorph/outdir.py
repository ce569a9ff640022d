"""Output folders: checked before anything is launched, written atomically, a full disk named.

The one place for these checks, used by run, sweep, accuracy, table and figures: `prepare_output`
(the folder can be made and written into, with some free space) and the atomic writers (a
temporary file in the same folder renamed into place, so a reader never sees half a file and a
failed write leaves the previous file intact). A write that fails for lack of space or quota is
an OutputError naming the file; the CLI prints it as one line and exits 1.
"""
from __future__ import annotations

import errno
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .errors import HygromorphError

MIN_FREE_BYTES = 50 * 2**20
NO_SPACE = (errno.ENOSPC, errno.EDQUOT)
_UMASK = os.umask(0o022)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK  # what open() would give; mkstemp's temporary files are 0600


def user_path(text: str | os.PathLike[str]) -> Path:
    """A path a user gave (a CLI argument, an API argument), made absolute against the caller's
    working folder. Every path is resolved once, where it is taken: FreeFEM runs inside a run's
    raw/ folder, where a relative path would point elsewhere."""
    return Path(text).expanduser().resolve()


class OutputError(HygromorphError, RuntimeError):
    """The output folder cannot take the results; the message says what to change."""


def no_space_error(path: Path) -> OutputError:
    return OutputError(f"no space left on device while writing {path}; free space or choose another --out")


@contextmanager
def writing(path: Path) -> Iterator[None]:
    """Turns a full disk (ENOSPC, EDQUOT) while writing `path` into an OutputError naming it."""
    try:
        yield
    except OSError as err:
        if err.errno in NO_SPACE:
            raise no_space_error(path) from None
        raise


def prepare_output(out: Path) -> None:
    """Creates `out` and checks that it can take a run: a file can be created in it, some space is free."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create the output folder {out}: {err.strerror}; choose another --out") from None
    try:  # a real write, not os.access: root passes os.access on folders it still cannot write (sysfs, ro mounts)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".hygromorph-write-check.")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        if err.errno in NO_SPACE:
            raise no_space_error(out) from None
        reason = (err.strerror or str(err)).lower()
        raise OutputError(f"cannot write into {out}: {reason}; choose another --out") from None
    free = shutil.disk_usage(out).free
    if free < MIN_FREE_BYTES:
        raise OutputError(f"only {free / 2**20:.0f} MiB free on the disk of {out}; free some space or choose another --out")


def write_atomic(path: Path, text: str) -> None:
    """Writes `text` to `path` through a temporary file in the same folder."""
    with writing(path):
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            os.fchmod(fd, FILE_MODE)
            with os.fdopen(fd, "w") as f:
                f.write(text)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def copy_atomic(src: Path, dst: Path) -> None:
    """Copies `src` to `dst` through a temporary file in the folder of `dst`."""
    with writing(dst):
        fd, tmp = tempfile.mkstemp(dir=dst.parent, prefix=f".{dst.name}.", suffix=".tmp")
        try:
            os.fchmod(fd, FILE_MODE)
            os.close(fd)
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
