"""Where a recording is written: a temporary `.part` name, renamed on a clean
finish, never over an existing file."""

from __future__ import annotations

import os
from pathlib import Path
from typing import BinaryIO, Literal

from sim.errors import RecordingError

PART_SUFFIX = ".part"

Overwrite = Literal["refuse", "rename"]


def part_path(path: Path, suffix: str = PART_SUFFIX) -> Path:
    """The temporary name a recording has while it is being written."""
    return path.with_name(path.name + suffix)


def _numbered(path: Path, n: int) -> Path:
    """run.mcap -> run-1.mcap, run-2.mcap, ..."""
    return path.with_name(f"{path.stem}-{n}{path.suffix}")


def claim(
    path: str | os.PathLike[str], overwrite: Overwrite, suffix: str = PART_SUFFIX
) -> tuple[Path, BinaryIO]:
    """Pick the final path and open its `.part` file exclusively for writing.

    Refuses (RecordingError) when the path or its temporary name exists, or with
    overwrite="rename" takes the first free `NAME-N.SUFFIX`.
    """
    if overwrite not in ("refuse", "rename"):
        raise RecordingError(f"overwrite = {overwrite!r}: allowed values 'refuse', 'rename'")
    final = Path(path)
    if not final.parent.is_dir():
        raise RecordingError(f"{final}: folder {final.parent} does not exist")
    candidate, n = final, 0
    while True:
        if candidate.exists():
            if overwrite == "refuse":
                raise RecordingError(
                    f"{candidate}: exists; refusing to overwrite a recording "
                    "(choose another name, or use overwrite='rename')"
                )
        else:
            try:
                return candidate, open(part_path(candidate, suffix), "xb")  # noqa: SIM115
            except FileExistsError:
                if overwrite == "refuse":
                    raise RecordingError(
                        f"{part_path(candidate, suffix)}: exists (an unfinished recording?); "
                        f"run `lockup recover {part_path(candidate, suffix)}` or remove it"
                    ) from None
            except OSError as exc:
                raise RecordingError(
                    f"{part_path(candidate, suffix)}: cannot create ({exc.strerror})"
                ) from None
        n += 1
        candidate = _numbered(final, n)


def publish(part: Path, final: Path) -> None:
    """Give a finished `.part` file its final name, never replacing an existing file."""
    try:
        os.link(part, final)  # fails if `final` exists: no-clobber and atomic
    except FileExistsError:
        raise RecordingError(
            f"{final}: appeared while recording; the recording stays in {part}"
        ) from None
    except OSError:
        # A file system without hard links: check, then rename.
        if final.exists():
            raise RecordingError(
                f"{final}: appeared while recording; the recording stays in {part}"
            ) from None
        os.replace(part, final)
        return
    os.unlink(part)
