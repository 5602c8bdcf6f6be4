"""Byte sources: .BIN file and a serial port (a real pseudo-terminal)."""
import os
import time
import tty

import pytest

from imu_position.errors import InputError
from imu_position.io.sources import (
    BinFileSource, SerialSource, SourceClosed, SourceDisconnected, open_source)
from imu_position.protocol import XimuDecoder, command

BIN_PATH = os.path.join(os.path.dirname(__file__), 'data', 'ximu', 'straightLine.BIN')


def test_bin_file_source_reads_everything_then_closes():
    with open(BIN_PATH, 'rb') as f:
        expected = f.read()
    got = bytearray()
    with BinFileSource(BIN_PATH, chunk=1000) as src:
        assert src.size == len(expected)
        while True:
            try:
                data = src.read(4096)
            except SourceClosed:
                break
            assert 0 < len(data) <= 1000
            got += data
        src.rewind()
        assert src.read(10) == expected[:10]
    assert bytes(got) == expected
    with pytest.raises(SourceClosed):
        src.read(1)
    with pytest.raises(SourceClosed):
        src.write(b'x')


def test_bin_file_source_bad_paths(tmp_path):
    with pytest.raises(InputError, match='no such file'):
        BinFileSource(str(tmp_path / 'missing.BIN'))
    with pytest.raises(InputError, match='directory'):
        BinFileSource(str(tmp_path))


def read_until(src, n, timeout=5.0):
    got = bytearray()
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += src.read(4096)
    return bytes(got)


def test_serial_source_on_a_pty_reads_writes_and_reports_unplug():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        src = SerialSource(os.ttyname(slave), baudrate=115200, rtscts=False, timeout=0.05)
        assert isinstance(open_source(os.ttyname(slave), rtscts=False), SerialSource)
        with open(BIN_PATH, 'rb') as f:
            payload = f.read(3000)
        os.write(master, payload)
        data = read_until(src, len(payload))
        assert data == payload
        assert len(XimuDecoder().feed(data)) > 0
        assert src.read(10) == b''                  # nothing now: empty, no exception
        src.write(command(0))                       # host->device request reaches the device
        assert os.read(master, 100) == command(0)
        os.close(master)                            # the device is unplugged
        master = None
        with pytest.raises(SourceDisconnected):
            for _ in range(100):
                src.read(10)
        with pytest.raises(SourceClosed):
            src.read(10)
        src.close()
    finally:
        if master is not None:
            os.close(master)
        os.close(slave)


def test_serial_source_missing_port_is_a_disconnect():
    with pytest.raises(SourceDisconnected, match='cannot open'):
        SerialSource('/dev/does-not-exist-imu', timeout=0.01)


def test_serial_source_accepts_pyserial_urls():
    src = SerialSource('loop://', rtscts=False, timeout=0.01)
    try:
        src.write(command(0))
        assert read_until(src, len(command(0))) == command(0)
        assert src.read(10) == b''
    finally:
        src.close()
    with pytest.raises(SourceDisconnected):
        SerialSource('nosuchscheme://x', timeout=0.01)
