"""Where variants run: a Dask `LocalCluster` on 127.0.0.1, or an existing scheduler by address.

The local cluster binds its scheduler and workers to loopback, so a sweep on one machine opens
no socket any other machine could reach. (Dask's scheduler starts its HTTP server — health and
metrics routes — even with the dashboard off, on ':8787', i.e. every interface, when given no
address; hence an explicit loopback address on an ephemeral port.) One thread per worker process: a
run is single-threaded Python and MuJoCo, so processes, not threads, give the parallelism.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from typing import Any

from server.sweep.spec import SweepError

INSTALL_HINT = "install it with: pip install 'dask[distributed]' optuna (or `make venv`)"


def import_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise SweepError(
            f"sweeps run on Dask distributed, which is missing; {INSTALL_HINT}"
        ) from None
    return distributed


def cores() -> int:
    """Cores this process may run on (its affinity, not the machine's count)."""
    return max(1, len(os.sched_getaffinity(0)))


def default_workers() -> int:
    return cores()


@contextlib.contextmanager
def open_client(
    *, address: str | None = None, workers: int | None = None, memory_mb: int | None = None
) -> Iterator[Any]:
    """A `distributed.Client`: on `address` (tcp://HOST:PORT) or on a fresh loopback cluster
    whose workers are restarted by their nanny past `memory_mb` (None: Dask's default share)."""
    distributed = import_distributed()
    if address is not None:
        if not address.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise SweepError(f"--address {address!r}: expected tcp://HOST:PORT of a Dask scheduler")
        try:
            client = distributed.Client(address, timeout=10)
        except (OSError, TimeoutError) as e:
            raise SweepError(f"--address {address}: no Dask scheduler answered ({e})") from None
        with client:
            yield client
        return
    n = default_workers() if workers is None else workers
    if n < 1:
        raise SweepError(f"--workers must be ≥ 1, got {n}")
    cluster = distributed.LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address="127.0.0.1:0",
        # A task's exception comes back to the client as its row; what the workers would log
        # besides is shutdown chatter (heartbeats to a scheduler that is closing).
        silence_logs=logging.CRITICAL,
        memory_limit=f"{memory_mb}MB" if memory_mb else "auto",
    )
    try:
        with distributed.Client(cluster) as client:
            yield client
    finally:
        cluster.close()
