"""The one compile cache (embedded/toolchain.py): a library is reused only for the same sources, compiler,
flags and target; `hilo validate` compiles nothing."""

import os
import shutil
import stat

import pytest
from typer.testing import CliRunner

from hilo_cli.cli.app import app
from hilo_cli.embedded.toolchain import cache_key, compile_library, compiler_identity

from helpers import PROBLEMS

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
SOURCE = {"f.c": "int f(void) { return 41 + 1; }\n"}


def test_library_is_reused_only_for_the_same_sources_compiler_and_flags(tmp_path, monkeypatch):
    monkeypatch.setenv("HILO_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("CC", raising=False)
    a = compile_library(SOURCE, "f.c", "libf.so", ("-O2",))
    before = a.stat().st_mtime_ns
    assert compile_library(SOURCE, "f.c", "libf.so", ("-O2",)) == a and a.stat().st_mtime_ns == before
    assert compile_library(SOURCE, "f.c", "libf.so", ("-O3",)) != a
    assert compile_library({"f.c": SOURCE["f.c"] + "\n"}, "f.c", "libf.so", ("-O2",)) != a
    wrapper = tmp_path / "bin" / "cc"  # the same gcc behind another name: another compiler to the cache
    wrapper.parent.mkdir()
    wrapper.write_text(f"#!/bin/sh\nexec {shutil.which('gcc')} \"$@\"\n")
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("CC", str(wrapper))
    assert compile_library(SOURCE, "f.c", "libf.so", ("-O2",)) != a
    monkeypatch.setenv("CC", f"{shutil.which('gcc')} -DFROM_CC")  # $CC is a command line, split like a shell
    assert compile_library(SOURCE, "f.c", "libf.so", ("-O2",)) != a
    assert len(list((tmp_path / "cache" / "lib").iterdir())) == 5
    assert not list((tmp_path / "cache" / "lib").glob("*/.build-*"))  # every build folder is gone


def test_a_missing_compiler_is_a_toolchain_error(monkeypatch):
    from hilo_cli.errors import ToolchainError

    monkeypatch.setenv("CC", "/no/such/cc")
    with pytest.raises(ToolchainError, match="no command on PATH"):
        compile_library(SOURCE, "f.c", "libf.so", ("-O2",))


def test_native_target_is_part_of_the_key():
    """-march=native is keyed by what it resolves to on this machine (gcc's expanded -march=<cpu>), so a
    cache copied to another CPU is not reused there."""
    ident = compiler_identity((shutil.which("gcc"),), ("-O3", "-march=native"))
    assert "-march=native" in ident and any(w.startswith("-march=") and w != "-march=native" for w in ident.split())
    assert cache_key(SOURCE, ("gcc",), ("-O3", "-march=native")) != cache_key(SOURCE, ("gcc",), ("-O3",))


@pytest.mark.parametrize("spec,sets", [
    ("lateral_car_hil.yaml", ["controller.solver.name=generated"]),
    ("bike_setpoint.yaml", ["model.discretization.method=rk4", "controller.solver.name=sqpmethod",
                            "controller.solver.compile=true"])])
def test_validate_compiles_nothing(tmp_path, monkeypatch, spec, sets):
    cache = tmp_path / "cache"
    monkeypatch.setenv("HILO_CACHE_DIR", str(cache))
    args = ["validate", str(PROBLEMS / spec)]
    for s in sets:
        args += ["--set", s]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert not cache.exists() or not any(os.scandir(cache))


def test_two_generated_solvers_of_one_spec_keep_their_own_warm_start(tmp_path, monkeypatch):
    """The solver's working set lives in static variables: each CSolver loads a copy of its own, so
    resetting one does not touch the other's warm start (same library, same process)."""
    from hilo_cli.control.condensing import condense_controller
    from hilo_cli.embedded.binding import load_generated
    from hilo_cli.embedded.codegen import Settings
    from hilo_cli.loop.problem import load_problem

    monkeypatch.setenv("HILO_CACHE_DIR", str(tmp_path))
    qp = condense_controller(load_problem(PROBLEMS / "lateral_car_hil.yaml"))
    a, b = (load_generated(qp, "same", Settings(precision="double")) for _ in range(2))
    x = [0.3, 0.0, 0.0]
    a.init()
    _, _, cold = a.solve(x)
    _, _, warm = a.solve(x)  # the same state again: the kept working set is optimal at once
    b.init()
    _, _, warm_again = a.solve(x)
    assert cold > 1 and warm == warm_again == 1


def test_cache_folder_is_chosen_by_hilo_cache_dir_then_xdg_then_home(tmp_path, monkeypatch):
    """Issue 9, class 10: the compile cache went to ~/.cache/hilo whatever the environment said."""
    from hilo_cli.embedded.toolchain import cache_dir

    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("HILO_CACHE_DIR")
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert cache_dir() == tmp_path / "home" / ".cache" / "hilo"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "hilo"
    monkeypatch.setenv("HILO_CACHE_DIR", str(tmp_path / "sandbox"))
    lib = compile_library(SOURCE, "f.c", "libf.so", ("-O2",))
    assert lib.is_relative_to(tmp_path / "sandbox")
    assert not (tmp_path / "xdg").exists() and not (tmp_path / "home").exists()
    assert stat.S_IMODE((tmp_path / "sandbox").stat().st_mode) == 0o700


def test_a_cache_others_can_write_is_refused(tmp_path, monkeypatch):
    """A library in the cache is loaded into hilo: a cache that other users can write would let them run code
    as whoever runs hilo, so it is refused, not used."""
    from hilo_cli.errors import ToolchainError

    monkeypatch.delenv("CC", raising=False)
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("HILO_CACHE_DIR", str(shared))
    with pytest.raises(ToolchainError, match="can be written by other users"):
        compile_library(SOURCE, "f.c", "libf.so", ("-O2",))
    assert not (shared / "lib").exists()
