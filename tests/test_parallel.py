"""geofire.parallel: ordered, bounded fan-out, here or on a Dask cluster (an in-process one:
the real-process cluster is tests/test_dask_cluster.py)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from geofire.errors import ConfigError
from geofire.parallel import cluster_active, iter_tasks, map_tasks


def _slow_square(x):
    time.sleep(0.02 * (x % 3))  # finish out of order on a multi-thread worker
    return x * x


def _fail_on_three(x):
    if x == 3:
        raise RuntimeError("part 3 is broken")
    return x


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    with Client(processes=False, n_workers=1, threads_per_worker=4, dashboard_address=None) as c:
        yield c


def test_here_without_a_cluster():
    assert not cluster_active()
    assert map_tasks(_slow_square, range(5)) == [0, 1, 4, 9, 16]
    with pytest.raises(ValueError, match="in_flight"):
        list(iter_tasks(_slow_square, [1], in_flight=0))


def test_on_a_cluster_in_order_and_bounded(client):
    assert cluster_active(client) and not cluster_active(False)
    pulled = []
    lock = threading.Lock()

    def items():
        for i in range(20):
            with lock:
                pulled.append(i)
            yield i

    seen = []
    for r in iter_tasks(_slow_square, items(), client=client, in_flight=3, name="t"):
        # items are read lazily: never more than in_flight ahead of what was yielded
        assert len(pulled) <= len(seen) + 1 + 3
        seen.append(r)
    assert seen == [i * i for i in range(20)]
    assert map_tasks(_slow_square, range(6), client=client) == [0, 1, 4, 9, 16, 25]
    assert map_tasks(_slow_square, [], client=client) == []
    assert map_tasks(_slow_square, range(3), client=False) == [0, 1, 4]


def test_a_failing_part_raises_and_cancels_the_rest(client):
    got = []
    with pytest.raises(RuntimeError, match="part 3 is broken"):
        for r in iter_tasks(_fail_on_three, range(10), client=client, in_flight=4):
            got.append(r)
    assert got == [0, 1, 2]


def test_fan_out_needs_a_predictor_factory(tmp_path, client):
    from geofire.grid import GeoGrid, write_raster
    from geofire.roads.infer import predict_raster

    g = GeoGrid.from_bounds((0, 0, 64, 64), 1.0, "EPSG:32631")
    src = write_raster(tmp_path / "o.tif", np.zeros((3, 64, 64), np.float32), g)
    with pytest.raises(ConfigError, match="predictor_factory"):
        predict_raster(src, lambda t: t[0], tmp_path / "p.tif", tile=64, overlap=0, stretch=None, fan_out=client)
