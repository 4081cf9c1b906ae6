"""The host C toolchain and hilo's compile cache: the one way hilo compiles C it generated (a compiled NMPC
step, a generated linear-MPC solver) into a shared library and reuses it.

A library is cached under ``cache_dir()/lib/<key>/``, the key a hash of the sources, the compiler, the flags,
the libraries and the target: the compiler's own account of what it will do (``cc <flags> -E -v``: its version, its
target triple and, for ``-march=native``, the instruction set that resolves to on this machine). So a
library is never reused by a different compiler, for other flags or on another CPU.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

from hilo_cli.errors import ToolchainError

STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


def c_compiler() -> tuple[str, ...]:
    """$CC (a command, split as a shell would: 'ccache gcc' works), else gcc, else cc."""
    cc = os.environ.get("CC")
    if cc:
        argv = tuple(shlex.split(cc))
        if argv and shutil.which(argv[0]):
            return argv
        raise ToolchainError(f"$CC is '{cc}', which is no command on PATH: unset CC or point it to a compiler")
    found = shutil.which("gcc") or shutil.which("cc")
    if found is None:
        raise ToolchainError("compiling generated C needs a C compiler (gcc or cc) on PATH, or $CC")
    return (found,)


def cache_dir() -> Path:
    """Where compiled libraries are kept: $HILO_CACHE_DIR (or its older name $HILO_CACHE), else
    $XDG_CACHE_HOME/hilo, else ~/.cache/hilo. Only `hilo run` with `compile: true` or the lmpc solver
    'generated', and `hilo hil`, write there."""
    base = os.environ.get("HILO_CACHE_DIR") or os.environ.get("HILO_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "hilo")
    return Path(base).absolute()


def private_folder(path: Path) -> Path:
    """``path`` created (mode 0700) where it is missing, and refused when another user owns it or others may
    write into it: a library there is loaded into hilo, so whoever can replace it runs code as the user."""
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = path.stat()
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise ToolchainError(f"the compile cache {path} belongs to another user: set HILO_CACHE_DIR to a folder "
                             "of your own")
    if st.st_mode & 0o022:
        raise ToolchainError(f"the compile cache {path} can be written by other users (mode "
                             f"{st.st_mode & 0o777:o}): chmod go-w it or set HILO_CACHE_DIR to a private folder")
    return path


def _run(argv: list[str], **kw) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(argv, capture_output=True, text=True, **kw)
    except OSError as e:
        raise ToolchainError(f"cannot run {argv[0]}: {e.strerror or e}") from None


@functools.lru_cache(maxsize=None)
def compiler_identity(cc: tuple[str, ...], flags: tuple[str, ...]) -> str:
    """What the compiler says it will do with these flags: version, target and expanded options."""
    run = _run([*cc, *flags, "-E", "-v", "-"], input="")
    if run.returncode != 0:
        raise ToolchainError(f"the C compiler {' '.join(cc)} refused the flags {' '.join(flags)}:\n"
                             f"{run.stderr[-2000:]}")
    return f"{shutil.which(cc[0]) or cc[0]} {' '.join(cc[1:])}\n{run.stderr}"


def cache_key(sources: dict[str, str], cc: tuple[str, ...], flags: tuple[str, ...], libs: tuple[str, ...] = ()) -> str:
    h = hashlib.sha256()
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + sources[name].encode() + b"\0")
    h.update("\0".join(flags + ("--",) + libs).encode() + b"\0")
    h.update(compiler_identity(cc, flags).encode())
    return h.hexdigest()[:24]


def compile_library(sources: dict[str, str], main: str, lib_name: str, flags: tuple[str, ...],
                    libs: tuple[str, ...] = ("-lm",)) -> Path:
    """The shared library ``lib_name`` built from ``sources`` (file name -> text; ``main`` is compiled, the
    others are its headers), from the cache when it was built before with the same key. Each build happens
    in a folder of its own; only the finished library and a copy of its sources are renamed into the key's
    folder, so parallel runs never see half of either."""
    cc = c_compiler()
    flags = tuple(flags) + ("-fPIC", "-shared")
    root = private_folder(cache_dir())
    folder = root / "lib" / cache_key(sources, cc, flags, libs)
    lib = folder / lib_name
    if lib.exists():
        return lib
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        for name, text in sources.items():
            Path(tmp, name).write_text(text, encoding="utf-8")
        run = _run([*cc, *flags, str(Path(tmp, main)), "-o", str(Path(tmp, lib_name)), *libs])
        if run.returncode != 0:
            raise ToolchainError(f"compiling {main} with {' '.join(cc)} failed:\n{run.stderr[-2000:]}")
        for name in sources:  # for whoever wants to read what was compiled
            os.replace(Path(tmp, name), folder / name)
        os.replace(Path(tmp, lib_name), lib)
    return lib
