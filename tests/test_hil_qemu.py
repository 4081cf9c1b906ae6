"""The generated firmware on an emulated Cortex-M4F (QEMU mps2-an386): strict cross-compilation, flash size,
and the end-to-end HIL loop over a pty, the board's inputs equal to the host build of the same code."""

import json
import shutil
import subprocess

import numpy as np
import pytest

from helpers import PROBLEMS

pytestmark = pytest.mark.skipif(
    any(shutil.which(t) is None for t in ("arm-none-eabi-gcc", "qemu-system-arm", "make", "gcc")),
    reason="needs gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm (.ci/run installs them)")
SPEC = PROBLEMS / "lateral_car_hil.yaml"


@pytest.mark.parametrize("method", ["dual_active_set", "fgm"])
def test_firmware_cross_compiles_strictly_and_fits(tmp_path, method):
    from hilo_cli.hil.boards import generate, make
    from hilo_cli.loop.problem import load_problem

    name = generate(load_problem(SPEC, [f"codegen.method={method}"]), tmp_path)
    make(tmp_path, "firmware")  # the Makefile's flags: -std=c99 -Wall -Wextra -Werror -pedantic, M4F hard float
    out = make(tmp_path, "size")
    line = next(ln for ln in out.splitlines() if ln.strip().endswith(f"{name}.m4f.o") and ln.split()[0].isdigit())
    text, data, bss = (int(v) for v in line.split()[:3])
    assert text + data <= 8192  # flash of the solver and its constant data
    assert data == 0  # every constant is const: nothing is copied to RAM
    for opt in ("-O0", "-Os", "-O3 -g"):  # warning-free at other levels too
        make(tmp_path, "clean")
        subprocess.run(["make", "-C", str(tmp_path), "firmware", f"ARM_OPT={opt}"], check=True, capture_output=True)
    flags = subprocess.run(["arm-none-eabi-readelf", "-A", str(tmp_path / "firmware" / f"{name}.elf")],
                           capture_output=True, text=True).stdout
    assert "Tag_ABI_VFP_args: VFP registers" in flags and "7E-M" in flags  # hard float, ARMv7E-M (M4)


def test_hil_100_steps_on_the_emulated_board(tmp_path):
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    r = CliRunner().invoke(app, ["hil", str(SPEC), "--emulate", "qemu", "--out", str(tmp_path / "r"), "--build",
                                 str(tmp_path / "b"), "--set", "simulation.steps=100", "--timeout", "5"])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "r" / "hil.json").read_text())
    assert rep["board"] == "emulated (qemu)" and rep["board_info"]["tick_hz"] == 25e6
    assert rep["vs_host_build"]["max_abs_u_difference"] <= 1e-5
    assert rep["link"]["bad_frames"] == 0 and rep["link"]["resends"] == 0
    ins = rep["board_instructions"]
    assert 1000 < ins["median"] < ins["max"] < 1e6  # deterministic instruction counts from SysTick
    summ = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summ["steps_completed"] == 100 and summ["success"]
    assert summ["max_constraint_violation"] <= 1e-5  # single precision, tolerance 1e-5
    X = np.genfromtxt(tmp_path / "r" / "trajectory.csv", delimiter=",", names=True)
    assert np.nanmax(np.abs(X["delta"])) <= 0.1 + 1e-7 and np.nanmax(np.abs(X["psi"])) <= 0.1 + 1e-5


def test_hil_over_a_socket_url(tmp_path):
    """QEMU's UART on a loopback TCP socket, the host on pyserial's socket:// URL."""
    import socket
    import time

    from typer.testing import CliRunner

    from hilo_cli.cli.app import app
    from hilo_cli.hil.boards import generate, make
    from hilo_cli.loop.problem import load_problem

    name = generate(load_problem(SPEC), tmp_path / "b")
    make(tmp_path / "b", "firmware")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    qemu = subprocess.Popen(["qemu-system-arm", "-M", "mps2-an386", "-display", "none", "-monitor", "none",
                             "-nodefaults", "-serial", f"tcp:127.0.0.1:{port},server=on,wait=off", "-icount",
                             "shift=0,sleep=off", "-kernel", str(tmp_path / "b" / "firmware" / f"{name}.elf")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):  # until QEMU listens
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.1).close()
                break
            except OSError:
                time.sleep(0.05)
        r = CliRunner().invoke(app, ["hil", str(SPEC), "--port", f"socket://127.0.0.1:{port}", "--out",
                                     str(tmp_path / "r"), "--set", "simulation.steps=30", "--no-plots"])
    finally:
        qemu.terminate()
        qemu.wait(5)
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "r" / "hil.json").read_text())
    assert rep["vs_host_build"]["max_abs_u_difference"] <= 1e-5 and rep["board_info"]["tick_hz"] == 25e6
