"""The host side of the board protocol: a request loop that detects, counts and re-requests bad frames,
reports timeouts, ignores stale answers and re-synchronizes with a board that restarts."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from hilo_cli.errors import LinkError
from hilo_cli.hil.protocol import BOOT, HELLO, INFO, INPUT, NACK, RESET, STATE, Decoder, encode


@dataclass
class LinkStats:
    requests: int = 0
    resends: int = 0
    timeouts: int = 0
    nacks: int = 0  # the board reported a bad frame from the host
    stale: int = 0  # answers to an earlier request
    restarts: int = 0  # BOOT frames seen after the first contact
    malformed: int = 0  # good CRC, wrong content

    def as_dict(self, decoder: Decoder) -> dict:
        d = dict(self.__dict__)
        d["bad_frames"] = decoder.bad
        d["noise_bytes"] = decoder.noise
        return d


@dataclass
class BoardInfo:
    nx: int
    nu: int
    N: int
    real_bytes: int
    method: int
    tick_hz: float


@dataclass
class Answer:
    u: list
    status: int
    iterations: int
    ticks: float
    round_trip: float
    tries: int = 1
    extra: dict = field(default_factory=dict)


class Link:
    """Request/answer over a pyserial-like port (read, write, in_waiting, timeout)."""

    def __init__(self, port, timeout: float = 1.0, retries: int = 5):
        self.port, self.timeout, self.retries = port, timeout, retries
        self.decoder = Decoder()
        self.stats = LinkStats()
        self.info: BoardInfo | None = None

    def _frames(self, until: float):
        while time.monotonic() < until:
            waiting = getattr(self.port, "in_waiting", 0)
            data = self.port.read(waiting or 1)
            if data:
                yield from self.decoder.feed(data)

    def hello(self, reset: bool = False) -> BoardInfo:
        """Asks the board who it is (HELLO -> INFO); a BOOT seen meanwhile answers as well. With reset, the
        board also clears its warm start (RESET -> INFO)."""
        for _ in range(self.retries + 1):
            self.port.write(encode(RESET if reset else HELLO))
            for f in self._frames(time.monotonic() + self.timeout):
                if f.type in (INFO, BOOT) and len(f.values) == 6:
                    v = f.values
                    self.info = BoardInfo(int(v[0]), int(v[1]), int(v[2]), int(v[3]), int(v[4]), float(v[5]))
                    return self.info
            self.stats.timeouts += 1
        raise LinkError(f"no board answered HELLO within {self.retries + 1} tries of {self.timeout:g} s: check "
                        "the port, that the firmware runs, and that nothing else holds the line")

    def solve(self, seq: int, x) -> Answer:
        """Sends STATE [seq, x] and returns the board's INPUT for this seq; re-sends after a NACK, a bad or
        missing answer, or a board restart. Only a CRC-valid answer carrying this seq is ever returned."""
        if self.info is None:
            self.hello()
        nu = self.info.nu
        frame = encode(STATE, [float(seq), *[float(v) for v in x]])
        self.stats.requests += 1
        start = time.monotonic()
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.resends += 1
            sent = time.monotonic()
            self.port.write(frame)
            for f in self._frames(sent + self.timeout):
                if f.type == INPUT:
                    if len(f.values) != 4 + nu:
                        self.stats.malformed += 1
                        continue
                    if f.values[0] != float(seq):
                        self.stats.stale += 1
                        continue
                    v = f.values
                    return Answer(list(v[4:]), int(v[1]), int(v[2]), float(v[3]), time.monotonic() - sent,
                                  attempt + 1)
                if f.type == NACK:
                    self.stats.nacks += 1
                    break
                if f.type == BOOT:
                    self.stats.restarts += 1
                    break
            else:
                self.stats.timeouts += 1
        raise LinkError(f"the board gave no valid answer to step {seq} in {self.retries + 1} tries "
                        f"({time.monotonic() - start:.2f} s, timeout {self.timeout:g} s each): bad frames "
                        f"{self.decoder.bad}, NACKs {self.stats.nacks}; check the cable, the baud rate and "
                        "that the board still runs")
