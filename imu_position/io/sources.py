"""Byte sources with one interface: `read(max_bytes) -> bytes`.

* Empty bytes mean "nothing right now" (a serial port with no data before its timeout).
* `SourceClosed` is raised when a file is exhausted (or the source was closed).
* `SourceDisconnected` is raised when a device vanishes (unplugged USB, removed port).
  There is no reconnect logic here: the caller (the driver node) creates a new source,
  with backoff, when it wants to try again.

Sources are context managers and have `close()`. `write(data)` sends bytes to a device
(serial only; a file source refuses it).
"""
from __future__ import annotations

import os

from imu_position.errors import InputError


class SourceError(Exception):
    """Base of the end-of-data conditions of a byte source."""


class SourceClosed(SourceError):
    """No more data will come (end of file, or the source was closed)."""


class SourceDisconnected(SourceError):
    """The device went away or could not be opened; a new source may succeed later."""


class ByteSource:
    def read(self, max_bytes: int = 4096) -> bytes:   # pragma: no cover - interface
        raise NotImplementedError

    def write(self, data: bytes) -> int:
        raise SourceClosed(f'{type(self).__name__} cannot send data')

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class BinFileSource(ByteSource):
    """A recorded byte stream (.BIN SD-card log or a serial capture), read in chunks."""

    def __init__(self, path: str, chunk: int = 4096):
        if chunk < 1:
            raise ValueError('chunk must be at least 1 byte')
        self.path = str(path)
        self.chunk = int(chunk)
        if os.path.isdir(self.path):
            raise InputError(f'{self.path}: is a directory, not an x-IMU .BIN log')
        from imu_position.io.files import check_input_file
        if os.path.lexists(self.path):
            check_input_file(self.path)       # a FIFO: said so, not opened (it would block)
        try:
            self._file = open(self.path, 'rb')
        except FileNotFoundError:
            raise InputError(f'{self.path}: no such file') from None
        except OSError as exc:
            raise InputError(f'{self.path}: cannot open ({exc.strerror})') from None
        self.size = os.fstat(self._file.fileno()).st_size
        self.position = 0

    def read(self, max_bytes: int = 4096) -> bytes:
        if self._file is None:
            raise SourceClosed(self.path)
        data = self._file.read(max(1, min(int(max_bytes), self.chunk)))
        if not data:
            raise SourceClosed(self.path)
        self.position += len(data)
        return data

    def rewind(self) -> None:
        """Start again from the beginning (replay loop)."""
        if self._file is None:
            raise SourceClosed(self.path)
        self._file.seek(0)
        self.position = 0

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class SerialSource(ByteSource):
    """A serial port through pyserial (x-IMU: 115200 baud, 8N1, RTS/CTS; A1).

    `port` is a device path (/dev/ttyUSB0, COM3) or a pyserial URL (loop://, socket://...).
    Opening failures and any error while reading or writing raise SourceDisconnected.
    `read` blocks at most `timeout` seconds and returns b'' if nothing arrived.
    """

    def __init__(self, port: str, baudrate: int = 115200, rtscts: bool = True,
                 xonxoff: bool = False, timeout: float = 0.05):
        import serial     # pyserial; imported here so the rest of the package does not need it
        self._serial_mod = serial
        self.port_name = str(port)
        options = dict(baudrate=int(baudrate), rtscts=bool(rtscts), xonxoff=bool(xonxoff),
                       timeout=float(timeout), write_timeout=max(float(timeout), 0.5))
        try:
            if '://' in self.port_name:         # pyserial URLs, e.g. loop:// or socket://
                self._port = serial.serial_for_url(self.port_name, **options)
            else:
                self._port = serial.Serial(self.port_name, **options)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise SourceDisconnected(f'{self.port_name}: cannot open ({exc})') from None

    def _errors(self):
        errors = (self._serial_mod.SerialException, OSError)
        try:
            import termios
            errors += (termios.error,)
        except ImportError:       # pragma: no cover - non-POSIX
            pass
        return errors

    def read(self, max_bytes: int = 4096) -> bytes:
        port = self._port
        if port is None:
            raise SourceClosed(self.port_name)
        try:
            waiting = port.in_waiting
            if waiting:
                return port.read(min(waiting, max(1, int(max_bytes))))
            first = port.read(1)            # waits up to the timeout
            if not first:
                return b''
            more = port.in_waiting
            if more and max_bytes > 1:
                first += port.read(min(more, int(max_bytes) - 1))
            return first
        except self._errors() as exc:
            self.close()
            raise SourceDisconnected(f'{self.port_name}: {exc}') from None

    def write(self, data: bytes) -> int:
        port = self._port
        if port is None:
            raise SourceClosed(self.port_name)
        try:
            written = port.write(bytes(data))
            port.flush()
            return written or 0
        except self._errors() as exc:
            self.close()
            raise SourceDisconnected(f'{self.port_name}: {exc}') from None

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:       # closing a vanished port may fail; it is gone anyway
                pass


def open_source(path_or_port: str, **serial_options) -> ByteSource:
    """A file path -> BinFileSource; a character device (/dev/tty*, COM*) -> SerialSource."""
    p = str(path_or_port)
    if p.upper().startswith('COM') or (os.path.exists(p) and not os.path.isfile(p)
                                       and not os.path.isdir(p)):
        return SerialSource(p, **serial_options)
    return BinFileSource(p)
