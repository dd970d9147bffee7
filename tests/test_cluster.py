"""The Dask client of a distributed run (simwire.cluster.DaskCluster), shared by
populations and tuning: what it reports when the cluster cannot serve, and what it
closes."""

from __future__ import annotations

import pytest

from simwire.cluster import DaskCluster
from simwire.errors import DistributedError

distributed = pytest.importorskip("distributed")


@pytest.fixture
def empty_cluster():
    cluster = distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None)
    with distributed.Client(cluster) as client:
        yield client
    cluster.close()


def test_an_unreachable_scheduler_is_a_distributed_error():
    with pytest.raises(DistributedError, match=r"cannot reach the Dask scheduler tcp://127\.0\.0\.1:9"):
        DaskCluster("tcp://127.0.0.1:9", timeout=1)


def test_a_cluster_without_workers_is_named_and_a_given_client_stays_open(empty_cluster):
    address = empty_cluster.scheduler.address
    with pytest.raises(DistributedError, match=f"the Dask cluster at {address} has no workers"):
        DaskCluster(client=empty_cluster)
    assert empty_cluster.status == "running"          # not ours: not closed
    allowed = DaskCluster(client=empty_cluster, need_workers=False)
    assert allowed.threads == 0
    allowed.close()
    assert empty_cluster.status == "running"


def test_a_local_cluster_is_started_counted_and_closed():
    made = DaskCluster(workers=1)
    try:
        assert made.threads == 1 and made.where == "1 local worker process"
        assert made.client.submit(sum, [1, 2, 3]).result() == 6
    finally:
        made.close()
    assert made.client.status == "closed"


def test_nothing_to_connect_to_is_a_value_error():
    with pytest.raises(ValueError, match="a client, a scheduler address or a number of workers"):
        DaskCluster()
