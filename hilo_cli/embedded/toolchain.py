"""The host C toolchain and hilo's compile cache: the one way hilo compiles C it generated (a compiled NMPC
step, a generated linear-MPC solver) into a shared library and reuses it.

A library is cached under ``cache_dir()/lib/<key>/``, the key a hash of the sources, the compiler, the flags
and the target: the compiler's own account of what it will do (``cc <flags> -E -v``: its version, its
target triple and, for ``-march=native``, the instruction set that resolves to on this machine). So a
library is never reused by a different compiler, for other flags or on another CPU. The library is built
under a temporary name and renamed into place, so parallel runs never load a half-written file.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

from hilo_cli.errors import ToolchainError

STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


def c_compiler() -> str:
    """$CC, else gcc, else cc."""
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise ToolchainError("compiling generated C needs a C compiler (gcc or cc) on PATH, or $CC")
    return cc


def cache_dir() -> Path:
    """$HILO_CACHE, else $XDG_CACHE_HOME/hilo, else ~/.cache/hilo."""
    base = os.environ.get("HILO_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or
                                                        os.path.expanduser("~/.cache"), "hilo")
    return Path(base)


@functools.lru_cache(maxsize=None)
def compiler_identity(cc: str, flags: tuple[str, ...]) -> str:
    """What the compiler says it will do with these flags: version, target and expanded options."""
    run = subprocess.run([cc, *flags, "-E", "-v", "-"], input="", capture_output=True, text=True)
    if run.returncode != 0:
        raise ToolchainError(f"the C compiler {cc} refused the flags {' '.join(flags)}:\n{run.stderr[-2000:]}")
    return f"{shutil.which(cc) or cc}\n{run.stderr}"


def cache_key(sources: dict[str, str], cc: str, flags: tuple[str, ...]) -> str:
    h = hashlib.sha256()
    for name in sorted(sources):
        h.update(name.encode() + b"\0" + sources[name].encode() + b"\0")
    h.update("\0".join(flags).encode() + b"\0")
    h.update(compiler_identity(cc, flags).encode())
    return h.hexdigest()[:24]


def compile_library(sources: dict[str, str], main: str, lib_name: str, flags: tuple[str, ...],
                    libs: tuple[str, ...] = ("-lm",)) -> Path:
    """The shared library ``lib_name`` built from ``sources`` (file name -> text; ``main`` is compiled, the
    others are its headers), from the cache when it was built before with the same key."""
    cc = c_compiler()
    flags = tuple(flags) + ("-fPIC", "-shared")
    folder = cache_dir() / "lib" / cache_key(sources, cc, flags)
    lib = folder / lib_name
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        (folder / name).write_text(text, encoding="utf-8")
    part = folder / f"{lib_name}.{os.getpid()}.part"
    run = subprocess.run([cc, *flags, str(folder / main), "-o", str(part), *libs], capture_output=True, text=True)
    if run.returncode != 0:
        raise ToolchainError(f"compiling {main} with {cc} failed:\n{run.stderr[-2000:]}")
    os.replace(part, lib)
    return lib
