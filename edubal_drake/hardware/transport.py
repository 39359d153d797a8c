"""Non-blocking transports for protocol frames: UDP datagrams and COBS-framed serial lines.

Both offer ``send(frame, address=None)`` and ``receive() -> [(frame, source)]``,
which returns immediately with whatever has arrived (possibly nothing), so a
Drake system can poll them from a periodic event without stalling the
simulator.
"""

from __future__ import annotations

import errno
import socket

from .protocol import cobs_decode, cobs_encode

__all__ = ["TransportError", "UdpTransport", "SerialTransport", "parse_address"]


class TransportError(RuntimeError):
    """A transport that cannot be opened; the message names the cause and the fix."""


def parse_address(text: str, what: str = "address") -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); ValueError with a one-line message otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{what}: expected HOST:PORT (e.g. 127.0.0.1:9750), got {text!r}")
    # A name (localhost, a robot's host name) as the IPv4 address the datagrams come from, so
    # that replies from it are recognised.
    try:
        host = socket.gethostbyname(host)
    except (OSError, UnicodeError):
        raise ValueError(f"{what}: cannot resolve host {host!r}; give an IPv4 address") from None
    return host, int(port)


class UdpTransport:
    """One UDP socket, non-blocking; one frame per datagram.

    Parameters
    ----------
    bind : (host, port)
        Local address; port 0 picks a free one. Loopback by default.
    peer : (host, port), optional
        Default destination of :meth:`send`.
    """

    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 0), peer: tuple[str, int] | None = None):
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(bind)
        except OSError as err:
            self._sock.close()
            if err.errno == errno.EADDRINUSE:
                raise TransportError(f"{bind[0]}:{bind[1]} is in use: choose another port "
                                     "(or stop the process that holds it)") from None
            raise TransportError(f"cannot bind {bind[0]}:{bind[1]}: {err.strerror}") from None
        self._sock.setblocking(False)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.peer = peer
        self.send_errors = 0

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def send(self, frame: bytes, address: tuple[str, int] | None = None) -> None:
        target = address or self.peer
        if target is None:
            return
        try:
            self._sock.sendto(frame, target)
        except OSError:  # e.g. ICMP port unreachable from an earlier datagram, buffer full
            self.send_errors += 1

    def receive(self, limit: int = 10000) -> list[tuple[bytes, tuple[str, int]]]:
        out = []
        for _ in range(limit):
            try:
                data, source = self._sock.recvfrom(4096)
            except BlockingIOError:
                break
            except OSError:  # ConnectionRefused from a previous send on some platforms
                continue
            out.append((data, source))
        return out

    def close(self) -> None:
        self._sock.close()


class SerialTransport:
    """A serial line (pyserial) carrying COBS-encoded frames, each terminated by a zero byte.

    Bytes that do not COBS-decode are counted in ``framing_errors`` and dropped.
    """

    SOURCE = "serial"

    def __init__(self, device: str, baudrate: int = 921600):
        import serial

        try:
            self._port = serial.Serial(device, baudrate=baudrate, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError) as err:
            raise TransportError(f"cannot open serial device {device}: {err}; check the path "
                                 "and permissions (dialout group)") from None
        fd = getattr(self._port, "fd", None)
        if fd is not None:  # POSIX: never block in write() when the line does not drain
            import os

            os.set_blocking(fd, False)
        self._buffer = bytearray()
        self.framing_errors = 0
        self.send_errors = 0
        self.peer = self.SOURCE

    @property
    def address(self) -> str:
        return self._port.port

    def send(self, frame: bytes, address=None) -> None:
        try:
            self._port.write(cobs_encode(frame) + b"\x00")
        except Exception:  # write timeout (buffer full): drop, like a lost datagram
            self.send_errors += 1

    def receive(self, limit: int = 10000) -> list[tuple[bytes, str]]:
        waiting = self._port.in_waiting
        if waiting:
            self._buffer += self._port.read(waiting)
        out = []
        while len(out) < limit:
            end = self._buffer.find(0)
            if end < 0:
                break
            chunk = bytes(self._buffer[:end])
            del self._buffer[:end + 1]
            if not chunk:
                continue
            try:
                out.append((cobs_decode(chunk), self.SOURCE))
            except ValueError:
                self.framing_errors += 1
        if len(self._buffer) > 65536:  # no terminator in a long stream: resynchronize
            self.framing_errors += 1
            self._buffer.clear()
        return out

    def close(self) -> None:
        self._port.close()
