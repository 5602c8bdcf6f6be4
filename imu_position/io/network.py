"""Network byte sources for the x-IMU3's Wi-Fi interfaces (spec B1), same interface as
imu_position.io.sources: `read(max_bytes) -> bytes` (b'' = nothing yet), `write(data)`,
`close()`; SourceDisconnected when the link fails. No reconnect logic here: the caller
(imu_position.driver.session) makes a new source, with backoff.

* TcpSource: a TCP client of the device's TCP server. The byte stream is the same as over
  USB; a closed or reset connection is a disconnect.
* UdpSource: binds a local port that the device sends its datagrams to. UDP has no
  connection, so silence is only reported (diagnostics' data_timeout), never a disconnect.
  Every datagram carries whole messages, so `message_boundaries` is True: the session ends
  a message that a datagram left open (a truncated datagram) instead of letting it swallow
  the first message of the next one. Commands go to (device_host, device_port), or, when no
  device address is given, back to the address the last datagram came from.
"""
from __future__ import annotations

import errno
import select
import socket
from typing import Optional, Tuple

from imu_position.io.sources import ByteSource, SourceClosed, SourceDisconnected

MAX_DATAGRAM = 65535


class TcpSource(ByteSource):
    message_boundaries = False

    def __init__(self, host: str, port: int, timeout: float = 0.05,
                 connect_timeout: float = 2.0):
        self.name = f'tcp://{host}:{int(port)}'
        self.timeout = float(timeout)
        try:
            self._sock = socket.create_connection((host, int(port)), timeout=connect_timeout)
        except (OSError, ValueError) as exc:
            raise SourceDisconnected(f'{self.name}: cannot connect ({exc})') from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.settimeout(None)
        self._sock.setblocking(False)

    def read(self, max_bytes: int = 4096) -> bytes:
        sock = self._sock
        if sock is None:
            raise SourceClosed(self.name)
        try:
            ready, _, _ = select.select([sock], [], [], self.timeout)
            if not ready:
                return b''
            data = sock.recv(max(1, int(max_bytes)))
        except (BlockingIOError, InterruptedError):
            return b''
        except OSError as exc:
            self.close()
            raise SourceDisconnected(f'{self.name}: {exc}') from None
        if not data:                    # orderly shutdown by the device
            self.close()
            raise SourceDisconnected(f'{self.name}: connection closed by the device')
        return data

    def write(self, data: bytes) -> int:
        sock = self._sock
        if sock is None:
            raise SourceClosed(self.name)
        try:
            sock.setblocking(True)
            sock.settimeout(0.5)
            sock.sendall(bytes(data))
            return len(data)
        except OSError as exc:
            self.close()
            raise SourceDisconnected(f'{self.name}: {exc}') from None
        finally:
            if self._sock is not None:
                self._sock.setblocking(False)

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass


class UdpSource(ByteSource):
    message_boundaries = True

    def __init__(self, bind_host: str, bind_port: int, device_host: str = '',
                 device_port: int = 0, timeout: float = 0.05):
        self.name = f'udp://{bind_host}:{int(bind_port)}'
        self.timeout = float(timeout)
        self._device: Optional[Tuple[str, int]] = (
            (device_host, int(device_port)) if device_host and device_port else None)
        self._last_sender: Optional[Tuple[str, int]] = None
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            # room for bursts while the host is busy (the kernel may cap it lower)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind((bind_host, int(bind_port)))
            sock.setblocking(False)
        except (OSError, ValueError, OverflowError) as exc:
            raise SourceDisconnected(f'{self.name}: cannot bind ({exc})') from None
        self._sock = sock
        self.local_address = sock.getsockname()

    def read(self, max_bytes: int = 4096) -> bytes:
        """One datagram (never part of one: max_bytes is ignored, a datagram is read whole)."""
        sock = self._sock
        if sock is None:
            raise SourceClosed(self.name)
        try:
            ready, _, _ = select.select([sock], [], [], self.timeout)
            if not ready:
                return b''
            data, sender = sock.recvfrom(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError):
            return b''
        except OSError as exc:
            if exc.errno == errno.ECONNREFUSED:     # an ICMP answer to a command we sent
                return b''
            self.close()
            raise SourceDisconnected(f'{self.name}: {exc}') from None
        self._last_sender = sender
        return data

    def write(self, data: bytes) -> int:
        sock = self._sock
        if sock is None:
            raise SourceClosed(self.name)
        target = self._device or self._last_sender
        if target is None:
            return 0                    # nowhere to send yet: the device has not spoken
        try:
            return sock.sendto(bytes(data), target)
        except OSError as exc:
            if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN):
                return 0
            raise SourceDisconnected(f'{self.name}: {exc}') from None

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass
