"""The results folder: hilo writes a run's files into a hidden sibling folder and then swaps it into place, and
only ever replaces a folder that it wrote itself (it holds the marker file MARKER).

The swap is one atomic exchange of the two folders where the system has it (Linux's renameat2 with
RENAME_EXCHANGE): a reader sees the old results or the new ones, complete, at every moment. Elsewhere it is two
renames, and a kill between them leaves the old folder under its hidden name, which the next run restores.
Hidden folders of runs that died (killed during a write) are removed by the next run into the same place.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

from hilo_cli import __version__
from hilo_cli.errors import Location, SpecError

MARKER = ".hilo-results"


def check_target(out_dir: Path, flag: str = "--out", earlier: Callable[[Path], bool] | None = None) -> Path:
    """The folder hilo may write results to: new, empty, or one it wrote before (SpecError, exit 2, else).
    ``earlier(folder)`` says whether a folder without the marker is what an earlier hilo wrote there (by
    default: results of `hilo run`)."""
    out_dir = Path(out_dir)
    where = Location(f"{flag} {out_dir}")
    full = Path(os.path.abspath(out_dir))
    cwd = Path.cwd().resolve()
    if full.exists() and (full.resolve() == cwd or full.resolve() in cwd.parents):
        raise SpecError("the results folder may not be the current folder or one above it", where,
                        hint="name a folder of its own, e.g. results/<name>")
    for parent in full.parents:
        if parent.exists():
            if not parent.is_dir():
                raise SpecError(f"{parent} is a file, not a folder", where)
            break
    if full.is_symlink() or (full.exists() and not full.is_dir()):
        raise SpecError("there is a file (or a link) of that name; hilo writes a folder there", where,
                        hint="choose another --out, or move the file")
    if full.is_dir() and not (full / MARKER).is_file() and any(full.iterdir()) and \
            not (earlier or _earlier_results)(full):
        raise SpecError("the folder exists and holds files that hilo did not write (it has no "
                        f"{MARKER}); hilo replaces only folders of its own results", where,
                        hint="choose another --out, or empty or delete the folder yourself")
    return full


def _earlier_results(folder: Path) -> bool:
    """A results folder of a hilo from before the marker: only its files, and a summary.json it wrote."""
    names = {p.name for p in folder.iterdir()}
    if not names <= {"trajectory.csv", "summary.json", "plots", "hil.json"} or "summary.json" not in names:
        return False
    try:
        return '"spec_sha256"' in (folder / "summary.json").read_text(encoding="utf-8")[:100_000]
    except (OSError, UnicodeDecodeError):
        return False


def staging(out_dir: Path) -> Path:
    """A new hidden sibling folder for the files of a run, with the marker in it."""
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    clean_leftovers(out_dir)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-{os.getpid()}-", dir=out_dir.parent))
    (tmp / MARKER).write_text(f"written by hilo {__version__}; hilo may replace this folder\n", encoding="utf-8")
    return tmp


@contextmanager
def staged(out_dir: Path):
    """The staging folder of ``out_dir`` (checked by check_target) to write into: put in its place when the
    block ends, removed when the block raises (what was there before stays)."""
    tmp = staging(out_dir)
    try:
        yield tmp
        publish(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _exchange(a: Path, b: Path) -> bool:
    """Swaps two paths atomically (renameat2 with RENAME_EXCHANGE); False where the system cannot."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return renameat2(at_fdcwd, os.fsencode(str(a)), at_fdcwd, os.fsencode(str(b)), rename_exchange) == 0


def publish(tmp: Path, out_dir: Path) -> None:
    """Puts the finished folder ``tmp`` in the place of ``out_dir`` (checked by check_target)."""
    if out_dir.is_dir() and _exchange(tmp, out_dir):
        shutil.rmtree(tmp, ignore_errors=True)  # now the old results
        return
    old = None
    if out_dir.is_dir():
        old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}-{tmp.name.rsplit('-', 1)[-1]}"
        os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_leftovers(out_dir: Path) -> None:
    """Removes the hidden folders of dead runs beside ``out_dir``; restores old results that a run killed
    between its two renames left under their hidden name."""
    parent = out_dir.parent
    if not parent.is_dir():
        return
    for kind in ("old", "tmp"):
        for p in sorted(parent.glob(f".{out_dir.name}.{kind}-*")):
            try:
                pid = int(p.name[len(f".{out_dir.name}.{kind}-"):].split("-")[0])
            except ValueError:
                continue
            if _alive(pid) or not (p / MARKER).is_file():
                continue
            if kind == "old" and not out_dir.exists():
                os.replace(p, out_dir)  # the new results never arrived: the old ones are the results
            else:
                shutil.rmtree(p, ignore_errors=True)
