"""Multi-host behaviour in Linux network namespaces: three "nodes" on one switch, zenoh over TCP.

Each node runs its router from a profile (the exact argv of ``profile_commands``); the node's
processes are clients of that router on loopback, and the node routers dial the hub (central).
"""

from __future__ import annotations

import pytest

from tests.deploy.conftest import CLIENT_BUS, alive, data, make_lab
from tests.deploy.fleet import star_profiles, start_profile

pytestmark = pytest.mark.integration

# the lease in deploy/zenoh/*.json5 is 3 s: a silent node must be seen gone well within this
LINK_LOSS_BOUND_S = 8.0


@pytest.fixture
def plain_fleet(request, tmp_path_factory, tmp_path):
    lab, procs = make_lab(request, tmp_path_factory, ["central", "sensor", "gpu"])
    profiles = star_profiles(lab, tmp_path, hub="central", services={})
    for node, path in profiles.items():
        start_profile(procs, lab, node, path)
    return lab, procs


def test_records_cross_three_nodes_and_a_lost_link_is_seen_and_healed(plain_fleet):
    lab, procs = plain_fleet
    watch = procs.watch(lab["central"], "dropped")
    watch.wait(lambda ev: any(e["event"] == "ready" for e in ev), 30, "the watcher on central")
    echo = procs.start(lab["sensor"], "echo", "-m", "tests.common.echo_service", *CLIENT_BUS)
    watch.wait(lambda ev: alive(ev, "echo"), 30, "echo on sensor alive at central")

    # gpu -> central -> sensor (frames), sensor -> central (one record per frame): every hop is a node link
    procs.run(lab["gpu"], "probe", "-m", "tests.deploy.probe", "--source", "gpu", "--frames", "20", *CLIENT_BUS)
    watch.wait(lambda ev: {e["frame_id"] for e in data(ev, "dropped", "gpu")} == set(range(20)), 20,
               "all 20 frames from gpu echoed by sensor, seen on central")

    mark = watch.mark()
    lab.unplug("sensor")
    lost_after = watch.wait(lambda ev: alive(ev, "echo", "delete"), LINK_LOSS_BOUND_S + 4, "echo gone", mark)
    assert lost_after <= LINK_LOSS_BOUND_S, f"link loss noticed only after {lost_after:.1f}s"
    assert echo.poll() is None, "the sensor's process must not notice more than its link"

    mark = watch.mark()
    lab.plug("sensor")
    back_after = watch.wait(lambda ev: alive(ev, "echo", "put"), 30, "echo back after replug", mark)
    procs.run(lab["gpu"], "probe2", "-m", "tests.deploy.probe", "--source", "gpu2", "--frames", "10", *CLIENT_BUS)
    watch.wait(lambda ev: len(data(ev, "dropped", "gpu2")) == 10, 20, "frames flow again after replug", mark)
    assert echo.poll() is None, "recovery must not need a restart"
    print(f"link loss seen after {lost_after:.2f}s, recovery after {back_after:.2f}s")
