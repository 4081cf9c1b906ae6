"""The frames of the board protocol (see templates/hilo_link.h.j2): 0xA5, type, length n, n bytes of
little-endian float32, CRC-16/CCITT-FALSE of type, length and payload (low byte first); and the decoder of
a byte stream into frames."""

from __future__ import annotations

import struct
from dataclasses import dataclass

START = 0xA5
HELLO, STATE, RESET = 0x01, 0x02, 0x03
BOOT, INFO, INPUT, NACK = 0x80, 0x81, 0x82, 0x7F
MAX_PAYLOAD = 252


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        crc &= 0xFFFF
    return crc


def encode(ftype: int, values=()) -> bytes:
    payload = struct.pack(f"<{len(values)}f", *values)
    body = bytes([ftype, len(payload)]) + payload
    c = crc16(body)
    return bytes([START]) + body + bytes([c & 0xFF, c >> 8])


@dataclass
class Frame:
    type: int
    values: tuple


class Decoder:
    """Turns a byte stream into frames. A frame that fails its CRC or has an impossible length is counted in
    `bad` and the scan goes on from the byte after its start byte, so a good frame right behind noise is kept."""

    def __init__(self):
        self.buf = bytearray()
        self.bad = 0
        self.noise = 0  # bytes outside any frame

    def feed(self, data: bytes) -> list[Frame]:
        self.buf += data
        out = []
        while True:
            i = self.buf.find(START)
            if i < 0:
                self.noise += len(self.buf)
                self.buf.clear()
                return out
            if i:
                self.noise += i
                del self.buf[:i]
            if len(self.buf) < 3:
                return out
            n = self.buf[2]
            if n > MAX_PAYLOAD or n % 4:
                self.bad += 1
                del self.buf[:1]
                continue
            if len(self.buf) < 5 + n:
                return out
            body = bytes(self.buf[1:3 + n])
            got = self.buf[3 + n] | (self.buf[4 + n] << 8)
            if crc16(body) != got:
                self.bad += 1
                del self.buf[:1]
                continue
            out.append(Frame(body[0], struct.unpack(f"<{n // 4}f", body[2:])))
            del self.buf[:5 + n]
