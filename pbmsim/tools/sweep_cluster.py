"""Sweeps on Dask (``pbmsim sweep --scheduler dask|tcp://HOST:PORT``, docs/sweep.md): the
scheduler address checked in form, then asked whether it is a Dask scheduler at all, before a
client connects to it, so that any other server (a web server, a database) is one message and
never a hang or a traceback; then the runs, submitted as workers take them."""

from __future__ import annotations

import ipaddress
import os
import re
import socket
import struct
from typing import Callable, Iterable

from pbmsim.errors import CommandError, Position

CLUSTER_MISSING = "pbmsim sweep --scheduler needs dask.distributed: pip install 'pbmsim[cluster]'"
#: Seconds to connect to a scheduler and hear its greeting, and for the client to connect.
CONNECT_SECONDS = 5.0
#: A Dask scheduler greets a new connection with a small handshake message [bytes].
_GREETING_BYTES = 1 << 16
_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):([0-9]{1,5})$")
_WHERE = Position("--scheduler")


def address_problem(scheduler: str) -> str | None:
    """Why ``scheduler`` is not pool, dask or a Dask address ``tcp://HOST:PORT`` (or ``tls://``),
    or None if it is one."""
    if scheduler in ("pool", "dask"):
        return None
    match = _ADDRESS.match(scheduler)
    ok = match is not None and 0 < int(match.group(3)) < 65536
    if ok and match.group(2).startswith("["):
        try:
            ipaddress.IPv6Address(match.group(2)[1:-1])
        except ValueError:
            ok = False
    if ok:
        return None
    from pbmsim.errors import shown

    return f"'{shown(scheduler, 80)}' is not pool, dask or a Dask address such as tcp://127.0.0.1:8786"


def check_scheduler(scheduler: str) -> None:
    """Refuse a ``--scheduler`` that is not pool, dask or a well-formed address; for a
    ``tcp://`` address, connect and read the first message: a Dask scheduler sends its handshake
    at once (8 bytes of length, then a small msgpack map), anything else is refused here, within
    ``CONNECT_SECONDS``. (A TLS scheduler is left to the client, which needs its certificates.)"""
    problem = address_problem(scheduler)
    if problem:
        raise CommandError.at(_WHERE, problem)
    if not scheduler.startswith("tcp://"):
        return
    host, _, port = scheduler[len("tcp://"):].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_SECONDS) as sock:
            sock.settimeout(CONNECT_SECONDS)
            length = _read(sock, 8)
            size = struct.unpack("<Q", length)[0] if len(length) == 8 else 0
            greeting = _read(sock, size) if 0 < size <= _GREETING_BYTES else b""
    except TimeoutError:
        raise _not_dask(scheduler, f"it said nothing within {CONNECT_SECONDS:g} s") from None
    except OSError as exc:
        raise CommandError.at(_WHERE, f"cannot reach the Dask scheduler at {scheduler} ({exc.strerror or exc}); "
                                      "start one (`dask scheduler`) or use --scheduler dask for a local cluster") from None
    if b"python" not in greeting or b"compression" not in greeting:
        heard = "closed the connection" if not length else f"its first bytes were {length!r}"
        raise _not_dask(scheduler, heard)


def _read(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            break
        data += chunk
    return data


def _not_dask(scheduler: str, why: str) -> CommandError:
    return CommandError.at(_WHERE, f"{scheduler} is not a Dask scheduler ({why}); give the address "
                                   "`dask scheduler` prints, or use --scheduler dask for a local cluster")


def connect(scheduler: str, jobs: int):
    """A Dask client (and the local cluster it runs on, or None); any failure to connect, of
    whatever kind, is one CommandError."""
    import logging

    from dask.distributed import Client, LocalCluster

    cluster = None
    try:
        if scheduler == "dask":
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR)
            return Client(cluster), cluster
        return Client(scheduler, timeout=f"{CONNECT_SECONDS:g}s"), None
    except Exception as exc:  # OSError, TimeoutError, ValueError, CommClosedError, even MemoryError
        if cluster is not None:
            cluster.close()
        if scheduler == "dask":
            raise CommandError.at(_WHERE, f"cannot start a local Dask cluster ({type(exc).__name__}: {exc})") from None
        raise _not_dask(scheduler, f"{type(exc).__name__}: {str(exc)[:200]}") from None


def run_dask(tasks: Iterable, jobs: int, scheduler: str, run: Callable, collect: Callable, result: Callable) -> None:
    """Run ``run(task)`` for every task on Dask, a few more in flight than there are workers so
    that planning goes on while they run; ``collect(result(future, task))`` as each finishes."""
    try:
        from dask.distributed import as_completed
    except ImportError:
        raise CommandError.at(_WHERE, CLUSTER_MISSING) from None
    client, cluster = connect(scheduler, jobs)
    try:
        window = max(4 * jobs, 64)
        pending = iter(tasks)
        futures: dict = {}
        done = as_completed()

        def submit() -> None:
            for task in pending:
                future = client.submit(run, task, key=f"pbmsim-sweep-{os.getpid()}-{task.index}", pure=False)
                futures[future] = task
                done.add(future)
                if len(futures) >= window:
                    return

        submit()
        for future in done:
            collect(result(future, futures.pop(future)))
            if len(futures) < window:
                submit()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
