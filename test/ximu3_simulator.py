"""A simulated x-IMU3 for driver tests: its byte stream (spec Part B, made with the project's
own encoder) over a pseudo-terminal (USB / serial), a TCP server or UDP datagrams, all on
this machine (127.0.0.1 only).

`make_stream()` builds the messages of a recording: inertial messages at `rate`, the
magnetometer at 20 Hz, the AHRS quaternion every `ahrs_every` samples, battery and
temperature at 1 Hz, notifications and error messages now and then, ASCII or binary. Each
entry keeps the decoded record of its own bytes: that is the truth a correct driver must
reproduce (ASCII values are what the 4-decimal text says).

SimulatedXimu3 sends them paced in real time, in chunks of a few ms (one datagram per chunk
over UDP), answers the host's ping and ahrs_axes_convention questions, and runs scripted
events before given samples:
  * garbage: bytes that can never decode into a message (wrong binary length, bad escape,
    wrong field count, unknown identifier, a long run without LF), each piece ending with LF;
  * unplug (pty: the pty pair goes away and comes back behind the same symlink; tcp: the
    server drops the connection and accepts the driver's next one); with mid_message the
    first half of the next message goes out before the cut: it is lost by construction;
  * truncate (udp): the next datagram is cut in the middle of a message: that one is lost;
  * pause (udp: the device is switched off and on; the stream's timestamps may restart).
`sent` lists every intact inertial record, in order; `sent_mag`, `sent_ahrs`, `sent_text`
likewise.
"""
from __future__ import annotations

import math
import os
import random
import select
import socket
import tempfile
import threading
import time
import tty
from dataclasses import dataclass
from typing import List, Optional, Tuple

from imu_position.protocol.ximu3 import Ximu3Command, Ximu3Decoder, encode_ascii, encode_binary

LOOPBACK = '127.0.0.1'


@dataclass
class Message:
    data: bytes
    record: object                  # the decoded message (Ximu3Message)
    is_sample: bool


def _decode_one(data: bytes):
    out = Ximu3Decoder().feed(data)
    assert len(out) == 1, data
    return out[0]


def motion(t: float):
    """A smooth, non-trivial motion: gyro (deg/s) and accel (g) of a sensor near rest."""
    gyro = (20 * math.sin(1.3 * t), -15 * math.sin(0.7 * t + 1), 30 * math.sin(0.4 * t))
    accel = (0.05 * math.sin(2.1 * t), -0.03 * math.cos(1.7 * t), 1.0 + 0.02 * math.sin(t))
    return gyro, accel


def make_stream(seconds: float, rate: float = 200.0, binary: bool = True,
                start_us: int = 10_000_000, ahrs_every: int = 4, mag_rate: float = 20.0,
                restart_at: Optional[int] = None, notes_every: float = 1.0,
                ahrs_letter: str = 'Q') -> List[Message]:
    """The messages of `seconds` of streaming. restart_at: the sample before which the
    device restarts (its timestamps start again near zero)."""
    enc = encode_binary if binary else encode_ascii
    out: List[Message] = []
    n = int(round(seconds * rate))
    interval = 1e6 / rate
    next_mag = next_slow = next_note = 0.0
    origin_us, origin_k = start_us, 0
    for k in range(n):
        if restart_at is not None and k == restart_at:
            origin_us, origin_k = 2_000, k
        us = int(round(origin_us + (k - origin_k) * interval))
        t = k / rate
        gyro, accel = motion(t)
        data = enc('I', us, gyro + accel)
        out.append(Message(data, _decode_one(data), True))
        if t >= next_mag:
            next_mag += 1.0 / mag_rate
            m = (0.4 * math.cos(0.2 * t), 0.4 * math.sin(0.2 * t), -0.8)
            data = enc('M', us + 100, m)
            out.append(Message(data, _decode_one(data), False))
        if k % ahrs_every == 0:
            yaw = 0.3 * t
            if ahrs_letter == 'Q':
                values = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            elif ahrs_letter == 'A':
                values = (0.0, 0.0, math.degrees(yaw))
            else:
                raise ValueError(ahrs_letter)
            data = enc(ahrs_letter, us, values)
            out.append(Message(data, _decode_one(data), False))
        if t >= next_slow:
            next_slow += 1.0
            for letter, values in (('B', (87.0, 3.9, 1.0)), ('T', (31.5,))):
                data = enc(letter, us, values)
                out.append(Message(data, _decode_one(data), False))
        if notes_every and t >= next_note:
            next_note += notes_every
            text = f'note {k}, all well'
            data = (encode_binary('N', us, text=text.encode()) if binary
                    else encode_ascii('N', us, text=text))
            out.append(Message(data, _decode_one(data), False))
            if k:
                text = f'error {k}: buffer overrun'
                data = (encode_binary('F', us, text=text.encode()) if binary
                        else encode_ascii('F', us, text=text))
                out.append(Message(data, _decode_one(data), False))
    return out


def garbage(rng: random.Random, size: int = 60) -> bytes:
    """Bytes that decode into rejected messages only, each piece ending with LF."""
    out = bytearray()
    while len(out) < size:
        choice = rng.randrange(6)
        if choice == 0:           # a binary inertial message of the wrong length
            out += encode_binary('I', 1, (0.0,) * 5)
        elif choice == 1:         # a bad escape sequence
            out += bytes((0xD4, 0xDB, 0x41)) + bytes(rng.randrange(1, 256) for _ in range(8)
                                                     ).replace(b'\n', b'\x01') + b'\n'
        elif choice == 2:         # wrong field count
            out += b'I,123,1.0,2.0\n'
        elif choice == 3:         # unknown identifier (binary and ASCII)
            out += bytes((0xFA, 1, 2, 3)) + b'\n' + b'Z,1,2,3\n'
        elif choice == 4:         # issue 22: fields a decoder must not trust
            out += rng.choice([
                b'\xdb\xdc' + encode_binary('I', 1, (0.0,) * 6)[1:],   # escaped ID: 0x0A
                b'\xdb\xdd' + encode_binary('I', 1, (0.0,) * 6)[1:],   # escaped ID: 0xDB
                b'I,' + b'9' * 30 + b',1,2,3,4,5,6\n',                 # stamp beyond 64 bits
                encode_binary('I', 1 << 63, (0.0,) * 6),                # stamp beyond int64
                b'{' + b'[' * 3000 + b'\n'])                           # JSON nested too deep
        else:                     # a run without a line break, over the length limit
            out += bytes(rng.randrange(0x20, 0x7F) for _ in range(4200)).replace(b'\n', b' ')
            out += b'\n'
    assert Ximu3Decoder().feed(bytes(out)) == []
    return bytes(out)


@dataclass
class Event:
    at_sample: int                  # before this inertial sample (0-based) goes out
    action: str                     # garbage | unplug | truncate | pause
    size: int = 60
    downtime: float = 0.3
    mid_message: bool = False


class SimulatedXimu3:
    def __init__(self, messages: List[Message], transport: str = 'pty', rate: float = 200.0,
                 events=(), seed: int = 3, directory: Optional[str] = None,
                 chunk_period: float = 0.004, udp_target: Optional[Tuple[str, int]] = None,
                 axes_convention=0, host_progress=None, interface: str = 'USB'):
        assert transport in ('pty', 'tcp', 'udp')
        self.messages = list(messages)
        self.transport = transport
        self.rate = float(rate)
        self.events = sorted(events, key=lambda e: e.at_sample)
        self.rng = random.Random(seed)
        self.chunk_period = chunk_period
        self.axes_convention = axes_convention
        self.host_progress = host_progress
        self.interface = interface
        self.dir = directory or tempfile.mkdtemp(prefix='ximu3_sim_')
        self.port = os.path.join(self.dir, 'ttyXIMU3')
        self.sent: list = []          # intact inertial records, in order
        self.sent_mag: list = []
        self.sent_ahrs: list = []
        self.sent_text: list = []     # notification and error records
        self.garbage = bytearray()
        self.unplugs = 0
        self.host_commands: List[object] = []
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._host_buffer = bytearray()
        self._thread = threading.Thread(target=self._run, name='ximu3-sim', daemon=True)
        self._master = self._slave = None
        self._server = self._client = None
        self._udp = None
        self.udp_target = udp_target
        if transport == 'tcp':
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind((LOOPBACK, 0))
            self._server.listen(1)
            self.tcp_port = self._server.getsockname()[1]
        elif transport == 'udp':
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._udp.bind((LOOPBACK, 0))
            self._udp.setblocking(False)
            self.udp_port = self._udp.getsockname()[1]

    # ------------------------------------------------------------------ links
    def plug(self) -> None:
        if self.transport == 'pty':
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            self._master, self._slave = master, slave
            tmp = self.port + '.new'
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self.port)
        elif self.transport == 'tcp':
            self._server.settimeout(0.1)
            while not self._stop.is_set():
                try:
                    client, _ = self._server.accept()
                    break
                except socket.timeout:
                    continue
            else:
                return
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._client = client

    def unplug(self) -> None:
        self.wait_drained()
        if self.transport == 'pty' and self._master is not None:
            os.close(self._master)
            os.close(self._slave)
            self._master = self._slave = None
        elif self.transport == 'tcp' and self._client is not None:
            self._serve_commands()
            try:
                self._client.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            self._client.close()
            self._client = None
        self.unplugs += 1

    def wait_drained(self, timeout: float = 10.0) -> bool:
        """Wait until the host decoded everything sent so far (host_progress() counts its
        inertial messages), then a little longer for the bytes behind the last one."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._serve_commands()
            if self.host_progress is None or self.host_progress() >= len(self.sent):
                time.sleep(0.1)
                return True
            time.sleep(0.002)
        return False

    def _write(self, data: bytes) -> None:
        if self.transport == 'udp':
            try:
                self._udp.sendto(data, self.udp_target)
            except OSError:
                pass
            return
        view = memoryview(data)
        while view and not self._stop.is_set():
            try:
                if self.transport == 'pty':
                    n = os.write(self._master, view)
                else:
                    n = self._client.send(view)
                view = view[n:]
            except BlockingIOError:
                fd = self._master if self.transport == 'pty' else self._client
                select.select([], [fd], [], 0.05)
            except OSError:
                return

    def _read_host(self) -> bytes:
        try:
            if self.transport == 'pty':
                return os.read(self._master, 4096) if self._master is not None else b''
            if self.transport == 'tcp':
                return self._client.recv(4096) if self._client is not None else b''
            data, sender = self._udp.recvfrom(65535)
            self._udp_sender = sender
            return data
        except (BlockingIOError, OSError):
            return b''

    def _serve_commands(self) -> None:
        """Answer ping and ahrs_axes_convention questions, as the device does."""
        data = self._read_host()
        if not data:
            return
        self._host_buffer += data
        *lines, rest = bytes(self._host_buffer).split(b'\n')
        self._host_buffer = bytearray(rest)
        dec = Ximu3Decoder()
        for line in lines:
            for c in dec.feed(line + b'\n'):
                if not isinstance(c, Ximu3Command):
                    continue
                self.host_commands.append(c)
                if c.key == 'ping':
                    answer = ('{"ping":{"interface":"%s","name":"x-IMU3","sn":"0123-4567"}}\n'
                              % self.interface).encode()
                elif c.key == 'ahrsaxesconvention':
                    answer = ('{"ahrs_axes_convention":%s}\n' % self.axes_convention).encode()
                else:
                    continue
                if self.transport == 'udp':
                    try:
                        self._udp.sendto(answer, self._udp_sender)
                    except OSError:
                        pass
                else:
                    self._write(answer)

    def wait_for_host(self, timeout: float = 15.0) -> bool:
        """pty/tcp: stream only once the host has asked (ping): bytes written before the
        host opened the port would be lost by design, not by the driver."""
        deadline = time.monotonic() + timeout
        seen = len(self.host_commands)
        while time.monotonic() < deadline and not self._stop.is_set():
            self._serve_commands()
            if any(c.key == 'ping' for c in self.host_commands[seen:]):
                return True
            time.sleep(0.002)
        return False

    # ------------------------------------------------------------------ device loop
    def start(self) -> 'SimulatedXimu3':
        if self.transport == 'pty':
            self.plug()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        for close in (lambda: os.close(self._master) if self._master is not None else None,
                      lambda: os.close(self._slave) if self._slave is not None else None,
                      lambda: self._client.close() if self._client else None,
                      lambda: self._server.close() if self._server else None,
                      lambda: self._udp.close() if self._udp else None):
            try:
                close()
            except OSError:
                pass
        self._master = self._slave = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _connect(self) -> None:
        if self.transport == 'tcp':
            self.plug()
        if self.transport != 'udp':
            self.wait_for_host()

    def _run(self) -> None:
        self._connect()
        events = list(self.events)
        sample = 0
        t0 = time.monotonic()
        chunk = bytearray()
        pending: list = []
        last_flush = t0
        i = 0
        truncate_next = False
        while i < len(self.messages) and not self._stop.is_set():
            m = self.messages[i]
            if m.is_sample and events and events[0].at_sample <= sample:
                event = events.pop(0)
                self._flush(chunk, pending)
                if event.action == 'garbage':
                    junk = garbage(self.rng, event.size)
                    self.garbage += junk
                    # over UDP garbage travels in datagrams of its own
                    self._write(junk)
                elif event.action == 'truncate':
                    truncate_next = True
                elif event.action in ('unplug', 'pause'):
                    if event.mid_message and self.transport != 'udp':
                        self._write(m.data[:len(m.data) // 2])     # this message is lost
                        i += 1
                        sample += 1
                    if event.action == 'unplug':
                        self.unplug()
                    else:
                        self.wait_drained()
                    self._stop.wait(event.downtime)
                    if event.action == 'unplug':
                        if self.transport == 'pty':
                            self.plug()
                        self._connect()
                    t0 = time.monotonic() - sample / self.rate
                continue
            if truncate_next and m.is_sample:
                truncate_next = False
                # one datagram: whole messages, then the first half of this one (lost)
                chunk += m.data[:len(m.data) // 2]
                self._flush(chunk, pending)
                i += 1
                sample += 1
                continue
            chunk += m.data
            pending.append(m)
            if m.is_sample:
                sample += 1
                due = t0 + sample / self.rate
                now = time.monotonic()
                if now - last_flush >= self.chunk_period:
                    self._flush(chunk, pending)
                    last_flush = now
                    self._serve_commands()
                if due > now:
                    self._stop.wait(due - now)
            i += 1
        self._flush(chunk, pending)
        self.wait_drained(timeout=5.0)
        self.finished.set()
        while not self._stop.is_set():          # keep answering until stopped
            self._serve_commands()
            self._stop.wait(0.01)

    def _flush(self, chunk: bytearray, pending: list) -> None:
        if not chunk:
            return
        self._write(bytes(chunk))
        for m in pending:
            kind = m.record.kind
            if kind == 'inertial':
                self.sent.append(m.record)
            elif kind == 'magnetometer':
                self.sent_mag.append(m.record)
            elif kind in ('quaternion', 'euler_angles'):
                self.sent_ahrs.append(m.record)
            elif kind in ('notification', 'error'):
                self.sent_text.append(m.record)
        chunk.clear()
        pending.clear()
