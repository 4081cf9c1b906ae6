"""Boards without hardware, for `hilo hil --emulate` and the tests: the generated firmware on QEMU's MPS2 AN386
(a Cortex-M4F; SysTick under -icount shift=0 counts 40 instructions per tick), or the host build of the same
protocol and solver on a pty. Either is started, gives a pyserial URL, and is stopped on exit."""

from __future__ import annotations

import os
import pty
import re
import shutil
import subprocess
import time
import tty
from pathlib import Path

from hilo_cli.control.base import generated_kind
from hilo_cli.embedded.codegen import write
from hilo_cli.errors import BoardError

INSTRUCTIONS_PER_TICK = 40.0  # mps2: 25 MHz SysTick, one instruction per ns under -icount shift=0


def generate(problem, folder: Path) -> str:
    """Writes the codegen project of the spec (its linear MPC or its learned law) into folder; returns the C
    name."""
    name, files, _ = generated_kind(problem.spec.controller).project(problem)
    write(files, folder)
    return name


def build_firmware(folder: Path, name: str) -> Path:
    """``make firmware`` in a generated project; the path of the ELF."""
    make(folder, "firmware")
    return Path(folder) / "firmware" / f"{name}.elf"


def make(folder: Path, target: str) -> str:
    if shutil.which("make") is None:
        raise BoardError("building the board needs make (Debian: apt install make)")
    run = subprocess.run(["make", "-C", str(folder), target], capture_output=True, text=True)
    if run.returncode != 0:
        raise BoardError(f"make {target} failed in {folder}:\n{(run.stdout + run.stderr)[-3000:]}")
    return run.stdout


def need_emulator() -> None:
    """BoardError unless the ARM cross compiler and QEMU are installed."""
    for tool, pkg in (("arm-none-eabi-gcc", "gcc-arm-none-eabi libnewlib-arm-none-eabi"),
                      ("qemu-system-arm", "qemu-system-arm")):
        if shutil.which(tool) is None:
            raise BoardError(f"--emulate needs {tool} (Debian: apt install {pkg})")


class QemuBoard:
    """A firmware ELF on qemu-system-arm -M mps2-an386, its UART0 on a pty."""

    def __init__(self, elf: Path):
        need_emulator()
        self.elf = Path(elf)
        self.proc = None
        self.url = None

    def __enter__(self):
        self.proc = subprocess.Popen(
            ["qemu-system-arm", "-M", "mps2-an386", "-display", "none", "-monitor", "none", "-nodefaults",
             "-serial", "pty", "-icount", "shift=0,sleep=off", "-kernel", str(self.elf)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 20
        seen = []
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            seen.append(line)
            m = re.search(r"char device redirected to (/dev/pts/\d+)", line)
            if m:
                self.url = m.group(1)
                return self
        self.__exit__()
        raise BoardError("QEMU did not open its serial pty: " + "".join(seen)[-500:])

    def __exit__(self, *exc):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc is not None and self.proc.stdout is not None:
            self.proc.stdout.close()
        return False

    def restart(self):
        """Stops and starts QEMU again (a board reset); the pty changes."""
        self.__exit__()
        return self.__enter__()


class HostBoard:
    """The host build of the firmware's protocol and solver (<name>_host_board) on a pty."""

    def __init__(self, folder: Path, name: str):
        self.folder, self.name = Path(folder), name
        make(self.folder, f"{name}_host_board")
        self.exe = self.folder / f"{name}_host_board"
        self.proc = None
        self.url = None

    def __enter__(self):
        master, slave = pty.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self.url = os.ttyname(slave)
        self._master, self._slave = master, slave
        self._spawn()
        return self

    def _spawn(self):
        self.proc = subprocess.Popen([str(self.exe)], stdin=self._master, stdout=self._master)

    def restart(self):
        """Kills the board program and starts it again on the same pty (a board reset mid-run)."""
        self._stop()
        self._spawn()
        return self

    def _stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)

    def __exit__(self, *exc):
        self._stop()
        for fd in ("_master", "_slave"):
            if getattr(self, fd, None) is not None:
                os.close(getattr(self, fd))
                setattr(self, fd, None)
        return False


def open_port(url: str, timeout: float = 0.01):
    """A pyserial port for any URL (device, pty, socket://host:port, loop://), raw, with a short read timeout."""
    import serial

    try:
        return serial.serial_for_url(url, baudrate=115200, timeout=timeout)
    except (serial.SerialException, ValueError, OSError) as e:
        raise BoardError(f"cannot open the serial port {url}: {e}") from None
