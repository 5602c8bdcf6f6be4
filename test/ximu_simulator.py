"""A simulated x-IMU on a pseudo-terminal, for serial tests (reusable by reliability tests).

The device writes real packet bytes (frames cut from an x-IMU byte stream such as
test/data/ximu/straightLine.BIN) to the master side of a pty, paced so that inertial
packets go out at `rate` Hz in USB-like chunks. The port name the driver opens is a
symlink (`sim.port`) that always points at the current slave, so it survives replugs:

  * unplug: the master and slave are closed (the driver's read fails like a removed
    USB device; reopening fails while the symlink is dangling), and after `downtime` a new
    pty pair appears behind the same symlink. With `mid_frame=True` the first half of
    the next frame is written before the unplug: that packet is lost by construction;
  * garbage: a burst of bytes that can never decode into a packet (short frames, real
    frames with a flipped data bit, an over-long run), ending with a terminator byte so
    that the next good frame starts cleanly.

`sent` lists, in order, every inertial packet (decoded record) whose frame went out
intact, which is exactly what a correct driver must publish. Register read requests
from the host (header 0x02) are answered from `registers`; after every plug the device
starts streaming once the host has sent its first request (pyserial discards what
arrived before the port was opened).
"""
from __future__ import annotations

import fcntl
import os
import random
import re
import select
import tempfile
import termios
import threading
import time
import tty
from dataclasses import dataclass
from typing import Dict, List, Optional

from imu_position.protocol.decoder import XimuDecoder
from imu_position.protocol.encoder import encode_packet
from imu_position.protocol.framing import decode_frame
from imu_position.protocol.packets import InertialMagPacket, RegisterPacket

_FRAME = re.compile(rb'[\x00-\x7f]*[\x80-\xff]')


def split_frames(data: bytes) -> List[bytes]:
    """Cut a byte stream at its terminator bytes (bit 7 set)."""
    return _FRAME.findall(data)


def bad_bytes(rng: random.Random, good_frames: List[bytes], size: int = 40) -> bytes:
    """Bytes that decode to rejected frames only, ending with a terminator."""
    out = bytearray()
    while len(out) < size:
        choice = rng.randrange(3)
        if choice == 0:                       # 1-3 byte frames: too short
            out += bytes(rng.randrange(0x80) for _ in range(rng.randrange(3)))
            out.append(0x80 | rng.randrange(0x80))
        elif choice == 1:                     # a real frame with one data bit flipped
            frame = bytearray(rng.choice(good_frames))
            i = rng.randrange(1, max(2, len(frame) - 2))   # not the last byte: padding bits
            frame[i] ^= 1 << rng.randrange(7)
            out += frame
        else:                                 # an over-long run
            out += bytes(rng.randrange(0x80) for _ in range(31 + rng.randrange(10)))
            out.append(0x80 | rng.randrange(0x80))
    return bytes(out)


@dataclass
class Event:
    at_sample: int            # before this inertial sample (0-based) is written
    action: str               # 'garbage' | 'unplug'
    size: int = 40            # garbage bytes
    downtime: float = 0.3     # unplug: seconds without a device
    mid_frame: bool = False   # unplug: after half of the next frame


class SimulatedXimu:
    def __init__(self, frames: List[bytes], rate: float = 256.0, events=(), seed: int = 1,
                 directory: Optional[str] = None, chunk_period: float = 0.004,
                 registers: Optional[Dict[int, int]] = None, host_progress=None):
        self.frames = list(frames)
        self.rate = float(rate)
        self.events = sorted(events, key=lambda e: e.at_sample)
        self.rng = random.Random(seed)
        self.chunk_period = chunk_period
        self.registers = dict(registers if registers is not None else {69: 9})
        self.host_progress = host_progress
        self.dir = directory or tempfile.mkdtemp(prefix='ximu_sim_')
        self.port = os.path.join(self.dir, 'ttyXIMU0')
        self.records = [self._decode(f) for f in self.frames]
        self.sent: List[InertialMagPacket] = []     # intact inertial packets, in order
        self.write_times: List[float] = []          # time.time() (the ROS clock) of each write
        # (first sample, time.time() it was due): sample k of a segment is due, i.e. taken
        # by the device, at start + (k - first) / rate; a new segment after every replug
        self.schedule: List[tuple] = []
        self.garbage = bytearray()                  # every garbage byte written
        self.unplugs = 0
        self.requests: List[int] = []               # register addresses asked for
        self.finished = threading.Event()
        self._master = self._slave = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='ximu-sim', daemon=True)
        self._host_buffer = bytearray()

    @staticmethod
    def _decode(frame: bytes):
        records = XimuDecoder().feed(frame)
        return records[0] if records else None

    # ------------------------------------------------------------------ pty handling
    def plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)                      # at once, before anyone opens the slave
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self.port + '.new'
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.port)             # the port name switches atomically

    def wait_for_host(self, timeout: float = 10.0) -> bool:
        """Wait until the host has opened the port, seen by its first request (the driver
        asks for registers on connect). pyserial flushes the input queue when it opens a
        port, so bytes written before that would be lost by design, not by the driver."""
        deadline = time.monotonic() + timeout
        seen = len(self.requests)
        while time.monotonic() < deadline and not self._stop.is_set():
            self._serve_requests()
            if len(self.requests) > seen:
                return True
            time.sleep(0.002)
        return False

    def unplug(self) -> None:
        if self._master is None:
            return
        self.wait_drained()
        os.close(self._master)
        os.close(self._slave)
        self._master = self._slave = None
        self.unplugs += 1

    def wait_drained(self, timeout: float = 10.0) -> bool:
        """Wait until the host has everything written so far, so that an unplug loses only
        what the test means to lose: `host_progress()` (if given, the number of inertial
        packets the host decoded) has reached the packets sent, and the slave's input
        queue stayed empty for 0.2 s (data can sit in the kernel's pty buffer before the
        queue shows it)."""
        deadline = time.monotonic() + timeout
        quiet_since = None
        while time.monotonic() < deadline:
            self._serve_requests()
            if self.host_progress is not None and self.host_progress() < len(self.sent):
                quiet_since = None
            else:
                pending = fcntl.ioctl(self._slave, termios.FIONREAD, b'\0\0\0\0')
                if int.from_bytes(pending, 'little') == 0:
                    quiet_since = quiet_since or time.monotonic()
                    if time.monotonic() - quiet_since > 0.2:
                        return True
                else:
                    quiet_since = None
            time.sleep(0.002)
        return False

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except BlockingIOError:            # host not reading: the device waits
                select.select([], [self._master], [], 0.05)
                if self._stop.is_set():
                    return

    def _serve_requests(self) -> None:
        """Answer register reads (0x02) sent by the host."""
        if self._master is None:
            return
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, OSError):
            return
        self._host_buffer += data
        for frame in split_frames(bytes(self._host_buffer)):
            packet = decode_frame(frame)
            if len(packet) == 4 and packet[0] == 0x02:
                address = (packet[1] << 8) | packet[2]
                self.requests.append(address)
                if address in self.registers:
                    self._write(encode_packet(RegisterPacket(0, address,
                                                             self.registers[address])))
        last = max((i for i, b in enumerate(self._host_buffer) if b & 0x80), default=-1)
        del self._host_buffer[:last + 1]

    # ------------------------------------------------------------------ device loop
    def start(self) -> 'SimulatedXimu':
        self.plug()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        if self._master is not None:
            os.close(self._master)
            os.close(self._slave)
            self._master = self._slave = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _run(self) -> None:
        self.wait_for_host()
        events = list(self.events)
        sample = 0
        t0 = time.monotonic()
        self.schedule.append((0, time.time()))
        chunk = bytearray()
        chunk_samples: List[InertialMagPacket] = []
        last_flush = t0
        i = 0
        while i < len(self.frames) and not self._stop.is_set():
            frame, record = self.frames[i], self.records[i]
            is_sample = isinstance(record, InertialMagPacket)
            if is_sample and events and events[0].at_sample <= sample:
                event = events.pop(0)
                self._flush(chunk, chunk_samples)
                if event.action == 'garbage':
                    junk = bad_bytes(self.rng, self.frames[:200], event.size)
                    self.garbage += junk
                    self._write(junk)
                elif event.action == 'unplug':
                    if event.mid_frame:
                        self._write(frame[:len(frame) // 2])   # this packet is lost
                        i += 1
                        sample += 1
                    self.unplug()
                    self._stop.wait(event.downtime)
                    self.plug()
                    self.wait_for_host()
                    t0 = time.monotonic() - sample / self.rate
                    self.schedule.append((len(self.sent), time.time()))
                continue
            chunk += frame
            if is_sample:
                chunk_samples.append(record)
                sample += 1
                due = t0 + sample / self.rate        # when the next sample is taken
                now = time.monotonic()
                if now - last_flush >= self.chunk_period:   # USB-like: a chunk every few ms
                    self._flush(chunk, chunk_samples)
                    last_flush = now
                    self._serve_requests()
                if due > now:
                    self._stop.wait(due - now)
            i += 1
        self._flush(chunk, chunk_samples)
        self.finished.set()

    def _flush(self, chunk: bytearray, samples: list) -> None:
        if chunk:
            self._write(bytes(chunk))
            self.sent.extend(samples)
            self.write_times.extend([time.time()] * len(samples))
            chunk.clear()
            samples.clear()
