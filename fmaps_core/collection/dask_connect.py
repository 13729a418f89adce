"""Connecting to a Dask scheduler with a hard deadline at every step, the handshake included.

``Client(address, timeout=...)`` can wait forever on a peer that accepts the connection and never
answers, and reads any other protocol's first bytes as a message length (a 3 EiB allocation). So the
address is first probed with a plain socket: connect within the deadline, then the scheduler's first
bytes (a Dask peer speaks first: an 8-byte length of its handshake message) within the deadline; only
then is the client made, itself under a wall-clock deadline.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

from ..errors import OptionError

__all__ = ["connect_client", "probe_scheduler"]

PROBE_SECONDS = 5.0  # connect, then the first answer
CLIENT_SECONDS = 20.0  # the whole Client() handshake
_MAX_HANDSHAKE = 1 << 20  # a Dask handshake is a few hundred bytes


def _host_port(address):
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise OptionError(f"Dask scheduler address {address!r}: expected tcp://host:port (e.g. tcp://127.0.0.1:8786).")
    return host.strip("[]"), int(port)


def probe_scheduler(address, seconds: float = PROBE_SECONDS) -> None:
    """Raise OptionError unless ``address`` accepts a TCP connection and answers like a Dask peer in time."""
    if "://" in address and not address.startswith(("tcp://", "tls://")):
        return  # inproc://, ucx:// ...: not a plain socket to probe; Client's own deadline applies
    host, port = _host_port(address)
    deadline = time.monotonic() + seconds
    try:
        sock = socket.create_connection((host, port), timeout=seconds)
    except OSError as exc:
        raise OptionError(f"cannot reach the Dask scheduler {address}: {exc.strerror or exc}; "
                          "is the scheduler running at that address?") from None
    if address.startswith("tls://"):  # a TLS server waits for the client's hello: only the connection is probed
        sock.close()
        return
    data = b""
    try:
        while len(data) < 8:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            sock.settimeout(left)
            chunk = sock.recv(8 - len(data))
            if not chunk:
                raise OptionError(f"the peer at {address} closed the connection without a Dask handshake; "
                                  "is it a Dask scheduler?")
            data += chunk
    except TimeoutError:
        raise OptionError(f"the peer at {address} accepted the connection but sent nothing in {seconds:g} s; "
                          "it is not a Dask scheduler (or it is stuck).") from None
    except OSError as exc:
        raise OptionError(f"cannot talk to the Dask scheduler {address}: {exc.strerror or exc}.") from None
    finally:
        sock.close()
    (size,) = struct.unpack("<Q", data)
    if not 0 < size <= _MAX_HANDSHAKE:
        raise OptionError(f"the peer at {address} does not speak the Dask protocol (its first bytes are "
                          f"{data!r}); give the address of a Dask scheduler.")


def connect_client(address, seconds: float = CLIENT_SECONDS):
    """``dask.distributed.Client(address)`` after :func:`probe_scheduler`, within ``seconds`` in all."""
    import dask
    from dask.distributed import Client

    probe_scheduler(address)
    box = {}

    def connect():
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{seconds:g}s"}):
                box["client"] = Client(address, timeout=f"{seconds:g}s")
        except BaseException as exc:  # reported in the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=connect, name="fmaps-dask-connect", daemon=True)
    thread.start()
    thread.join(seconds + 5.0)
    if thread.is_alive():
        raise OptionError(f"the Dask scheduler {address} did not complete the handshake in {seconds + 5.0:g} s.")
    if "error" in box:
        exc = box["error"]
        if isinstance(exc, (OSError, TimeoutError, ValueError)):
            raise OptionError(f"cannot reach the Dask scheduler {address}: {exc}") from None
        raise exc
    return box["client"]
