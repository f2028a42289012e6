"""The Dask cluster a sweep runs on: a local one (one worker process per core) or an
existing scheduler, and a check that its workers run this xquad-hil."""
from __future__ import annotations

import logging
import os

from ..errors import UserError
from .worker import probe


class SweepError(UserError):
    """A sweep that cannot start (bad folder, unreachable cluster): one line."""


def local_cluster(n_workers: int | None):
    """One worker process per core, one thread each; quiet; on 127.0.0.1 only; no dashboard
    (the scheduler's small HTTP server, which it always starts, on a free port)."""
    import dask
    from distributed import LocalCluster
    n = n_workers or os.cpu_count() or 1
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": False},
                            silence_logs=logging.CRITICAL)


def connect(scheduler: str | None, workers: int | None):
    """(client, cluster or None) for the local default or an existing scheduler."""
    from distributed import Client
    if scheduler is None:
        cluster = local_cluster(workers)
        return Client(cluster), cluster
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as e:
        raise SweepError(f"--scheduler {scheduler}: cannot reach the Dask scheduler "
                         f"({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None
    try:
        client.wait_for_workers(1, timeout=30)
    except TimeoutError:
        client.close()
        raise SweepError(f"--scheduler {scheduler}: no worker joined within 30 s "
                         f"(start some: dask worker {scheduler})") from None
    return client, None


def check_workers(client, scheduler: str | None) -> int:
    from .. import __version__
    try:
        versions = client.run(probe)
    except Exception as e:
        raise SweepError(f"{scheduler or 'local cluster'}: the workers cannot run xquad-hil "
                         f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
                         f"install it on every worker: pip install 'xquad-hil[sweep]'") from None
    bad = {w: v for w, v in versions.items() if v != __version__}
    if bad:
        w, v = next(iter(bad.items()))
        raise SweepError(f"{scheduler}: worker {w} runs xquad-hil {v}, this is {__version__}")
    return len(versions)
