"""The serial protocol: CRC-16/CCITT-FALSE in Python and in the generated C, the frame decoders on both
sides, and the HIL loop over a pty to the host build of the board (the firmware's protocol and solver code)
with corrupted, dropped and delayed bytes and a board restart: every bad frame is detected, and every input
applied is the one the board's solver computed for that step."""

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from hilo_cli.errors import LinkError
from hilo_cli.hil.link import Link
from hilo_cli.hil.protocol import BOOT, HELLO, INFO, INPUT, NACK, STATE, Decoder, crc16, encode

from helpers import PROBLEMS

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="needs gcc and make")
SPEC = PROBLEMS / "lateral_car_hil.yaml"


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    from hilo_cli.hil.boards import generate
    from hilo_cli.loop.problem import load_problem

    folder = tmp_path_factory.mktemp("board")
    problem = load_problem(SPEC)
    return problem, folder, generate(problem, folder)


def test_crc_check_value_and_frames():
    assert crc16(b"123456789") == 0x29B1  # the catalogued check value of CRC-16/CCITT-FALSE
    f = encode(STATE, [7.0, 0.25, -1.5])
    assert f[0] == 0xA5 and f[1] == STATE and f[2] == 12 and len(f) == 17
    assert crc16(f[1:-2]) == f[-2] | (f[-1] << 8)


def test_python_decoder_resynchronizes_after_noise_and_bad_frames():
    good = encode(INPUT, [1.0, 0.0, 3.0, 40.0, -0.1])
    bad = bytearray(encode(INPUT, [2.0, 0.0, 3.0, 40.0, 0.05]))
    bad[7] ^= 0x10
    stream = b"\x00\xa5\x13" + bytes(bad) + good + bytes([0xA5, 0x82, 7]) + encode(NACK)
    d = Decoder()
    frames = []
    for i in range(0, len(stream), 3):  # in pieces, as a serial port delivers them
        frames += d.feed(stream[i:i + 3])
    assert [f.type for f in frames] == [INPUT, NACK]
    assert frames[0].values[0] == 1.0 and abs(frames[0].values[4] + 0.1) < 1e-7
    assert d.bad >= 2  # the corrupted frame and the impossible length 7


class Stub:
    """The generated link + solver in a shared library, with the board's write captured."""

    def __init__(self, folder, name):
        (folder / "stub.c").write_text(f"""#include "{name}_link.h"
static unsigned char out_[8192];
static int n_out_;
void {name}_board_write(const unsigned char *b, int n) {{ int i; for (i = 0; i < n; ++i) out_[n_out_++] = b[i]; }}
unsigned long {name}_board_ticks(void) {{ return 0ul; }}
int stub_take(unsigned char *dst) {{ int i, n = n_out_; for (i = 0; i < n; ++i) dst[i] = out_[i]; n_out_ = 0; return n; }}
""")
        lib = folder / "libstub.so"
        subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-g", "-fPIC", "-shared",
                        "-fsanitize=undefined", "-fno-sanitize-recover=all", str(folder / "stub.c"),
                        str(folder / f"{name}_link.c"), str(folder / f"{name}.c"), "-o", str(lib)], check=True)
        self.so = ctypes.CDLL(str(lib))
        self.name = name
        self.so[f"{name}_link_init"](ctypes.c_ulong(1000), ctypes.c_ulong(0xFFFFFFFF))

    def feed(self, data: bytes) -> tuple[list[int], list]:
        rets = [self.so[f"{self.name}_link_feed"](ctypes.c_ubyte(b)) for b in data]
        buf = (ctypes.c_ubyte * 8192)()
        n = self.so.stub_take(buf)
        return rets, Decoder().feed(bytes(buf[:n]))


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_c_decoder_answers_good_frames_and_nacks_bad_ones(project):
    from hilo_cli.control.condensing import condense_controller
    from hilo_cli.embedded.binding import load_generated
    from hilo_cli.embedded.codegen import Settings

    problem, folder, name = project
    stub = Stub(folder, name)
    _, boot = stub.feed(b"")
    assert [f.type for f in boot] == [BOOT]
    _, frames = stub.feed(b"\x11\x22" + encode(HELLO))  # noise first
    assert frames[0].type == INFO and frames[0].values[:3] == (3.0, 1.0, 20.0)
    x = [0.3, 0.0, 0.0]
    frame = bytearray(encode(STATE, [1.0, *x]))
    frame[5] ^= 0x01
    rets, frames = stub.feed(bytes(frame))
    assert rets[-1] == -1 and [f.type for f in frames] == [NACK]
    rets, frames = stub.feed(bytes([0xA5, STATE, 200]))  # longer than any request: refused at once
    assert rets[-1] == -1 and [f.type for f in frames] == [NACK]
    rets, frames = stub.feed(encode(STATE, [1.0, *x]))
    assert rets[-1] == 1 and frames[0].type == INPUT and frames[0].values[0] == 1.0
    solver = load_generated(condense_controller(problem), name, Settings.from_spec(problem.spec.codegen))
    solver.init()
    U, status, iters = solver.solve(np.float32(x))
    assert frames[0].values[1:3] == (float(status), float(iters)) and frames[0].values[4] == np.float32(U[0])
    again = stub.feed(encode(STATE, [1.0, *x]))[1]
    assert again[0].values == frames[0].values  # a repeated request is answered from the last solution


class FaultyPort:
    """A pyserial port with a bad line: each byte, either way, may be dropped, corrupted or delayed."""

    def __init__(self, port, seed=1, p_drop=0.002, p_flip=0.002, p_delay=0.002, delay=0.15):
        self.port, self.rng = port, np.random.default_rng(seed)
        self.p = (p_drop, p_flip, p_delay)
        self.delay = delay
        self.injected = {"dropped": 0, "flipped": 0, "delayed": 0}

    def _mangle(self, data: bytes) -> bytes:
        import time

        out = bytearray()
        for b in data:
            r = self.rng.random()
            if r < self.p[0]:
                self.injected["dropped"] += 1
                continue
            if r < self.p[0] + self.p[1]:
                self.injected["flipped"] += 1
                b ^= 1 << int(self.rng.integers(8))
            elif r < sum(self.p):
                self.injected["delayed"] += 1
                time.sleep(self.delay)
            out.append(b)
        return bytes(out)

    def write(self, data: bytes) -> int:
        self.port.write(self._mangle(data))
        return len(data)

    def read(self, n: int) -> bytes:
        return self._mangle(self.port.read(n))

    @property
    def in_waiting(self) -> int:
        return self.port.in_waiting


def board_loop(problem, port, steps, restart_at=None, board=None):
    from hilo_cli.hil.runner import BoardController
    from hilo_cli.loop.closed_loop import run_closed_loop

    link = Link(port, timeout=0.1, retries=20)
    ctrl = BoardController(problem, link)
    if restart_at is not None:
        solve = ctrl.solve

        def solve_and_reset(x, t=0.0, z=None):
            if ctrl.seq == restart_at:
                board.restart()
            return solve(x, t, z)

        ctrl.solve = solve_and_reset
    problem.spec.simulation.steps = steps
    return run_closed_loop(problem, controller=ctrl), link, ctrl


def test_bad_line_every_bad_frame_detected_and_no_wrong_input_applied(project):
    from hilo_cli.hil.boards import HostBoard, open_port
    from hilo_cli.hil.runner import host_build_difference

    problem, folder, name = project
    with HostBoard(folder, name) as board:
        port = open_port(board.url)
        clean, _, _ = board_loop(problem, port, 100)
        port.close()
    with HostBoard(folder, name) as board:
        faulty = FaultyPort(open_port(board.url), p_drop=0.004, p_flip=0.004, p_delay=0.003)
        res, link, ctrl = board_loop(problem, faulty, 100)
        faulty.port.close()
    stats = link.stats.as_dict(link.decoder)
    assert sum(faulty.injected.values()) > 10 and faulty.injected["flipped"] > 0 and faulty.injected["dropped"] > 0
    assert stats["bad_frames"] + stats["nacks"] > 0 and stats["resends"] > 0
    assert res.success and res.steps == 100
    # the same inputs as over a clean line: nothing wrong was ever applied
    np.testing.assert_array_equal(res.U, clean.U)
    assert host_build_difference(problem, ctrl.sent, res.U) <= 1e-6


def test_board_restart_mid_run_is_resynchronized(project):
    from hilo_cli.hil.boards import HostBoard, open_port

    problem, folder, name = project
    with HostBoard(folder, name) as board:
        port = open_port(board.url)
        res, link, _ = board_loop(problem, port, 60, restart_at=30, board=board)
        port.close()
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.loop.problem import load_problem

    ref = run_closed_loop(load_problem(SPEC, ["simulation.steps=60"]))
    assert res.success and res.steps == 60
    assert link.stats.restarts == 1  # the BOOT frame of the restarted board was seen, and the step re-sent
    np.testing.assert_allclose(res.U, ref.U, atol=2e-5)


def test_no_board_is_a_clear_timeout(tmp_path):
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app
    from hilo_cli.hil.boards import open_port

    with pytest.raises(LinkError, match="no board answered HELLO"):
        Link(open_port("loop://"), timeout=0.05, retries=1).hello()  # our own frames come back: no answer
    r = CliRunner().invoke(app, ["hil", str(SPEC), "--port", "loop://", "--timeout", "0.05", "--retries", "1",
                                 "--out", str(tmp_path / "r")])
    assert r.exit_code == 1 and "no board answered HELLO" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(app, ["hil", str(SPEC), "--port", "/dev/does-not-exist", "--out", str(tmp_path / "r")])
    assert r.exit_code == 1 and "cannot open the serial port" in r.output
    assert not (tmp_path / "r").exists()  # nothing written


def test_cli_hil_on_the_host_board(tmp_path):
    import json

    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    r = CliRunner().invoke(app, ["hil", str(SPEC), "--emulate", "host", "--out", str(tmp_path / "r"),
                                 "--set", "simulation.steps=80"])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "r" / "hil.json").read_text())
    assert rep["vs_host_build"]["max_abs_u_difference"] <= 1e-6
    assert rep["vs_exact_mpc"]["max_abs_u_difference"] <= 2e-5
    assert rep["link"]["bad_frames"] == 0 and rep["board_info"]["method"] == "dual_active_set"
    assert (tmp_path / "r" / "plots" / "hil_vs_exact.png").exists() and (tmp_path / "r" / "trajectory.csv").exists()


def test_board_program_under_asan_and_ubsan_on_a_hostile_stream(project, tmp_path):
    """The host board (protocol + solver, the firmware's code) built with the sanitizers, fed noise, truncated,
    corrupted, oversized and good frames on standard input: it answers every good request and nothing breaks."""
    problem, folder, name = project
    exe = tmp_path / "board_san"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-g", "-O1",
                    "-fsanitize=address,undefined", "-fno-sanitize-recover=all", str(folder / "host_board.c"),
                    str(folder / f"{name}_link.c"), str(folder / f"{name}.c"), "-o", str(exe)], check=True)
    rng = np.random.default_rng(7)
    stream = bytearray(rng.integers(0, 256, 300, dtype=np.uint8).tobytes())
    good = 0
    for k in range(40):
        frame = bytearray(encode(STATE, [float(k + 1), *rng.uniform(-0.2, 0.2, 3)]))
        kind = k % 4
        if kind == 1:
            frame[3 + int(rng.integers(12))] ^= 0x40
        elif kind == 2:
            frame = frame[:7]  # cut short: eats into the next frame, which then fails its CRC too
        else:
            good += 1
        stream += frame + bytes([0xA5, 0x02, 255]) * (kind == 3)
    stream += encode(HELLO)
    out = subprocess.run([str(exe)], input=bytes(stream), capture_output=True, timeout=60)
    assert out.returncode == 0, out.stderr.decode()[-2000:]
    frames = Decoder().feed(out.stdout)
    types = [f.type for f in frames]
    assert types[0] == BOOT and types[-1] == INFO
    answered = {f.values[0] for f in frames if f.type == INPUT}
    # every good frame is answered, also the ones behind a cut frame (the board feeds a failed frame's bytes
    # again from the next start byte on), and every bad frame gets a NACK
    assert answered == {float(k + 1) for k in range(40) if k % 4 in (0, 3)} and good == 20
    assert types.count(NACK) >= 20 and all(f.values[1] in (0.0, 1.0, 2.0) for f in frames if f.type == INPUT)


@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_cmake_builds_the_generated_project(project, tmp_path):
    _, folder, name = project
    build = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(folder), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"], check=True,
                   capture_output=True)
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True)
    assert (build / f"lib{name}.so").exists() and (build / f"{name}_host_board").exists()


def test_cli_hil_refuses_what_it_cannot_do(tmp_path):
    from typer.testing import CliRunner

    from hilo_cli.cli.app import app

    r = CliRunner().invoke(app, ["hil", str(SPEC)])
    assert r.exit_code == 2 and "give either --port URL or --emulate" in r.output
    r = CliRunner().invoke(app, ["hil", str(SPEC), "--emulate", "fpga"])
    assert r.exit_code == 2 and "--emulate is qemu or host" in r.output
    r = CliRunner().invoke(app, ["hil", str(PROBLEMS / "bike_setpoint.yaml"), "--emulate", "host"])
    assert r.exit_code == 2 and "bike_setpoint.yaml:" in r.output and "needs an lmpc controller" in r.output


@pytest.mark.skipif(shutil.which("g++") is None, reason="needs g++")
def test_arduino_sketch_builds_and_answers_with_a_stand_in_core(project, tmp_path):
    """The sketch compiled as C++ with Arduino.h included first (as the Arduino IDE does) against a stand-in for the Arduino core whose Serial
    replays bytes: setup() announces the board, loop() answers a STATE with the solver's input."""
    _, folder, name = project
    sketch = folder / "arduino" / name
    (tmp_path / "Arduino.h").write_text("""#pragma once
#include <stddef.h>
#include <stdint.h>
struct FakeSerial {
    const uint8_t *in; size_t n_in, pos; uint8_t out[4096]; size_t n_out;
    void begin(long) {}
    explicit operator bool() const { return true; }
    int available() { return (int)(n_in - pos); }
    int read() { return in[pos++]; }
    size_t write(const uint8_t *b, int n) { for (int i = 0; i < n; ++i) out[n_out++] = b[i]; return (size_t)n; }
};
extern FakeSerial Serial;
unsigned long micros();
""")
    (tmp_path / "core.cpp").write_text("""#include "Arduino.h"
#include <stdio.h>
FakeSerial Serial;
unsigned long micros() { static unsigned long t = 0; return t += 7; }
void setup();
void loop();
int main() {
    static uint8_t buf[256];
    size_t n = fread(buf, 1, sizeof buf, stdin);
    Serial.in = buf; Serial.n_in = n; Serial.pos = 0; Serial.n_out = 0;
    setup();
    while (Serial.available() > 0) loop();
    fwrite(Serial.out, 1, Serial.n_out, stdout);
    return 0;
}
""")
    objs = []
    for c in (f"{name}.c", f"{name}_link.c"):
        obj = tmp_path / (c + ".o")
        subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", str(sketch / c), "-o",
                        str(obj)], check=True)
        objs.append(str(obj))
    exe = tmp_path / "sketch"
    subprocess.run(["g++", "-std=c++11", "-Wall", "-Wextra", "-Werror", f"-I{tmp_path}", f"-I{sketch}", "-include",
                    "Arduino.h", "-x", "c++",
                    str(sketch / f"{name}.ino"), "-x", "none", str(tmp_path / "core.cpp"), *objs, "-o", str(exe)],
                   check=True)
    out = subprocess.run([str(exe)], input=encode(STATE, [1.0, 0.3, 0.0, 0.0]), capture_output=True, timeout=30)
    frames = Decoder().feed(out.stdout)
    assert [f.type for f in frames] == [BOOT, INPUT]
    assert frames[1].values[0] == 1.0 and frames[1].values[1] == 0.0 and abs(frames[1].values[4] + 0.1) < 1e-6
    assert frames[0].values[5] == 1e6  # ticks are microseconds on an Arduino
    for c in (f"{name}.c", f"{name}.h", f"{name}_link.c", f"{name}_link.h"):  # the same sources as the host build
        assert (sketch / c).read_text() == (folder / c).read_text()


PENDULUM = """hilo: 1
name: pendulum_hil
model:
  time: continuous
  dt: 0.05
  states:
    theta: {min: -1, max: 1}
    omega: {}
  inputs:
    tau: {min: -4, max: 4}
  parameters: {g: {value: 9.81}, l: {value: 1.0}, d: {value: 0.2}}
  equations: |
    dtheta/dt = omega
    domega/dt = -g/l*sin(theta) - d*omega + tau
  x0: {theta: 0.9, omega: 0}
controller:
  type: lmpc
  horizon: 15
  Q: [10, 1]
  R: 0.1
  x_ref: {theta: 0.3}
  u_ref: {tau: U_REF}
simulation:
  steps: 120
"""


def test_hil_with_a_nonlinear_plant_and_a_set_point(tmp_path):
    """A pendulum held at 0.3 rad (u_ref = g sin 0.3): the host simulates the nonlinear plant, the board solves the
    linear MPC about the set point in deviation variables; the loop equals the exact MPC's on the same plant."""
    import math

    from hilo_cli.hil.boards import HostBoard, generate, open_port
    from hilo_cli.hil.runner import BoardController
    from hilo_cli.loop.closed_loop import run_closed_loop
    from hilo_cli.loop.problem import load_problem

    spec = tmp_path / "pendulum.yaml"
    spec.write_text(PENDULUM.replace("U_REF", repr(9.81 * math.sin(0.3))))  # the equilibrium input
    problem = load_problem(spec)
    name = generate(problem, tmp_path / "board")
    with HostBoard(tmp_path / "board", name) as board:
        port = open_port(board.url)
        res = run_closed_loop(problem, controller=BoardController(problem, Link(port, timeout=1.0)))
        port.close()
    ref = run_closed_loop(load_problem(spec))
    assert res.success and res.steps == 120
    np.testing.assert_allclose(res.U, ref.U, atol=1e-4)
    assert abs(res.X[-1, 0] - 0.3) < 1e-3 and np.max(np.abs(res.U)) <= 4 + 1e-6  # at the set point, within bounds
    assert np.sum(np.abs(res.U[:10] - 4) < 1e-6) >= 3  # the input bound was active on the way
