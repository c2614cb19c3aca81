"""Where outputs are written: checked up front, written under a temporary name,
published atomically, never over an existing file.

Every command that writes a file goes through this module:

    final = check_output(args.output, (".npz", ".mcap"), inputs=[args.config])
    with atomic_output(final) as (_, fh):  # writes FINAL.part, fsyncs, links to FINAL
        fh.write(data)

* `check_output` refuses, before any work starts and with one line, an output
  that is an input, a directory, an existing file (or its `.part`), in a missing
  or unwritable folder, or has a suffix the command does not write;
* `atomic_output` (and `claim` + `publish`, used by the recording writer) write
  `NAME.part`, fsync it, and give it its final name with a hard link (atomic and
  no-clobber: it fails if the name appeared meanwhile), else a checked rename;
  on an error the temporary file is removed, on an interrupt (Ctrl-C, SIGTERM)
  it is removed too unless the caller asks to keep it (`keep_on_interrupt`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import BinaryIO, Literal

from sim.errors import OutputError, RecordingError

PART_SUFFIX = ".part"

Overwrite = Literal["refuse", "rename"]


def part_path(path: Path, suffix: str = PART_SUFFIX) -> Path:
    """The temporary name a file has while it is being written."""
    return path.with_name(path.name + suffix)


def _numbered(path: Path, n: int) -> Path:
    """run.mcap -> run-1.mcap, run-2.mcap, ..."""
    return path.with_name(f"{path.stem}-{n}{path.suffix}")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and a.samefile(b))
    except OSError:
        return False


def free_name(path: str | os.PathLike[str], suffix: str = PART_SUFFIX) -> Path:
    """`path`, or the first of NAME-1.EXT, NAME-2.EXT, ... that is free (with its
    temporary name): for default output names, which are numbered, not refused."""
    p, n = Path(path), 0
    candidate = p
    while candidate.exists() or part_path(candidate, suffix).exists():
        n += 1
        candidate = _numbered(p, n)
    return candidate


def check_output(
    path: str | os.PathLike[str],
    suffixes: Iterable[str],
    *,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    option: str = "-o",
    temp_suffix: str = PART_SUFFIX,
) -> Path:
    """The output path, checked before any work starts (OutputError, one line).

    Refused: a suffix not in `suffixes`, one of the `inputs`, a directory, an
    existing file or its temporary `NAME.part`, a folder that does not exist
    or cannot be written.
    """
    p = Path(path)
    allowed = tuple(suffixes)
    shown = f"{option} {p}"
    if str(path) == "" or p.name in ("", ".", ".."):
        raise OutputError(f"{shown}: not a file name")
    for src in inputs:
        if src is not None and _same_file(p, Path(src)):
            raise OutputError(f"{shown}: is the input file; refusing to write over it")
    if p.is_dir():
        raise OutputError(f"{shown}: is a directory; give a file name ending in {allowed[0]}")
    if allowed and not p.name.endswith(allowed):
        raise OutputError(
            f"{shown}: wrong file type {p.suffix or '(none)'!r} (allowed: {', '.join(allowed)})"
        )
    if p.exists() or p.is_symlink():
        raise OutputError(f"{shown}: exists; refusing to overwrite it (choose another name)")
    part = part_path(p, temp_suffix)
    if part.exists():
        raise OutputError(
            f"{shown}: {part} exists (an unfinished or interrupted output); "
            "recover or remove it first"
        )
    parent = p.parent
    if not parent.is_dir():
        raise OutputError(f"{shown}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{shown}: folder {parent} is not writable")
    return p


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
    if final.is_dir():
        raise RecordingError(f"{final}: is a directory, not a file name")
    candidate, n = final, 0
    while True:
        if candidate.exists() or candidate.is_symlink():
            if overwrite == "refuse":
                raise RecordingError(
                    f"{candidate}: exists; refusing to overwrite it "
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
            f"{final}: appeared while writing; the output stays in {part}"
        ) from None
    except OSError:
        # A file system without hard links: check, then rename.
        if final.exists():
            raise RecordingError(
                f"{final}: appeared while writing; the output stays in {part}"
            ) from None
        os.replace(part, final)
        _fsync_dir(final.parent)
        return
    os.unlink(part)
    _fsync_dir(final.parent)


def _fsync_dir(folder: Path) -> None:
    """Make a new directory entry durable (where the platform allows it)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def discard(part: Path) -> None:
    """Remove a temporary file that will not be published (no error if gone)."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(part)


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike[str],
    *,
    overwrite: Overwrite = "refuse",
    suffix: str = PART_SUFFIX,
    keep_on_interrupt: bool = False,
) -> Iterator[tuple[Path, BinaryIO]]:
    """Write a file under `NAME.part` and publish it as NAME only when the block ends
    without an error; yields (final path, open temporary file).

    On an exception the `.part` file is removed; on KeyboardInterrupt it is kept
    when `keep_on_interrupt` (the caller has marked it as interrupted).
    """
    final, fh = claim(path, overwrite, suffix)
    part = part_path(final, suffix)
    try:
        yield final, fh
        fh.flush()
        os.fsync(fh.fileno())
    except KeyboardInterrupt:
        fh.close()
        if not keep_on_interrupt:
            discard(part)
        raise
    except BaseException:
        fh.close()
        discard(part)
        raise
    fh.close()
    publish(part, final)
