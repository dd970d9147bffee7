"""The Dask client of a distributed run: one given, one connected to a scheduler, or a
:class:`distributed.LocalCluster` of worker processes started here.

Populations (:mod:`simwire.population`) and tuning (:mod:`simwire.tune.evaluate`) both
reach their workers through :class:`DaskCluster`, so a scheduler that cannot be reached,
or a cluster without workers, is reported the same way (:class:`~simwire.errors.DistributedError`).
"""

from __future__ import annotations

from .errors import DistributedError
from .extras import require

__all__ = ["DaskCluster"]


class DaskCluster:
    """A Dask client for one run, closed by :meth:`close` only if it was made here.

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://host:port`` of a running scheduler.
    workers : int, optional
        Without ``scheduler`` and ``client``: start a LocalCluster of this many worker
        processes, one thread each.
    client : distributed.Client, optional
        An existing client (never closed here).
    timeout : float
        Seconds to wait for the scheduler.
    purpose : str
        What needs Dask, for the missing-extra message.
    need_workers : bool
        Raise if the cluster has no worker threads.

    Attributes
    ----------
    client : distributed.Client
    distributed : module
        The ``distributed`` package.
    where : str
        The cluster in words, for messages.
    threads : int
        Worker threads in the cluster when connected.
    """

    def __init__(self, scheduler=None, workers=None, client=None, *, timeout=30,
                 purpose="a Dask cluster (--workers, --scheduler)", need_workers=True):
        self.distributed = require("distributed", purpose)
        self.cluster, self.own = None, client is None
        if client is not None:
            self.client, self.where = client, f"the Dask cluster at {client.scheduler.address}"
        elif scheduler:
            try:
                self.client = self.distributed.Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                raise DistributedError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
            self.where = f"the Dask cluster at {scheduler}"
        elif workers:
            self._start_local(int(workers))
        else:
            raise ValueError("DaskCluster needs a client, a scheduler address or a number of workers")
        try:
            self.threads = sum(self.client.nthreads().values())
        except (OSError, TimeoutError) as exc:
            self.close()
            raise DistributedError(f"the Dask scheduler {scheduler or ''} does not answer: {exc}") from None
        if need_workers and self.threads < 1:
            self.close()
            raise DistributedError(f"{self.where} has no workers")

    def _start_local(self, workers: int):
        import logging
        # one thread per process: the chunks' native engine then runs single-threaded
        self.cluster = self.distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                     dashboard_address=None, silence_logs=logging.WARNING)
        self.client = self.distributed.Client(self.cluster)
        self.where = f"{workers} local worker process{'es' * (workers != 1)}"

    def close(self):
        """Close the client and the local cluster if they were made here."""
        if self.own:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()
