"""Multi-host behaviour in Linux network namespaces: three "nodes" on one switch, zenoh over TCP.

Each node runs its router from a profile (the exact argv of ``profile_commands``); the node's
processes are clients of that router on loopback, and the node routers dial the hub (central).
"""

from __future__ import annotations

import pytest

from proto.streams import GATEWAY_HTTP
from tests.deploy.conftest import CLIENT_BUS, Watcher, alive, data, make_lab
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


# ---- mutual TLS and access control -------------------------------------------------------------------
@pytest.fixture(scope="module")
def secure_fleet(request, tmp_path_factory):
    """central (hub), sensor, gpu with fleet certificates and the shipped per-node ACL configs, plus an
    intruder whose certificate (CN "sensor", impersonating it) comes from another CA."""
    from services.deploy.certs import NodeSpec, make_fleet

    lab, procs = make_lab(request, tmp_path_factory, ["central", "sensor", "gpu", "intruder"])
    out = tmp_path_factory.mktemp("fleet")
    certs = make_fleet(out / "ca", [NodeSpec.parse(f"central={lab['central'].address}"), NodeSpec.parse("sensor"),
                                    NodeSpec.parse("gpu")])
    foreign = make_fleet(out / "foreign", [NodeSpec.parse("sensor")], ca_name="someone else's CA")

    def tls(node):
        if node == "intruder":
            return {"root_ca": foreign.ca_cert, "certificate": foreign.cert("sensor"), "private_key": foreign.key("sensor")}
        return {"root_ca": certs.ca_cert, "certificate": certs.cert(node), "private_key": certs.key(node)}

    from tests.deploy.fleet import ZENOH

    def router_config(node):
        return ZENOH / f"router-{'sensor' if node == 'intruder' else node}.json5"

    profiles = star_profiles(lab, out, hub="central", services={}, scheme="tls", router_config=router_config, tls=tls)
    for node, path in profiles.items():
        start_profile(procs, lab, node, path)
    watch = procs.watch(lab["central"], "camera.stereo", "dropped")
    watch.wait(lambda ev: any(e["event"] == "ready" for e in ev), 30, "the watcher on central")
    echo = procs.start(lab["gpu"], "echo", "-m", "tests.common.echo_service", *CLIENT_BUS)
    watch.wait(lambda ev: alive(ev, "echo"), 30, "echo on gpu alive at central over TLS")
    return lab, procs, watch, echo


def _probe(procs, node, name, *args):
    return procs.run(node, name, "-m", "tests.deploy.probe", "--source", name, *args, *CLIENT_BUS)


def test_fleet_certificates_exchange_frames_and_a_foreign_certificate_cannot_join(secure_fleet):
    lab, procs, watch, _ = secure_fleet
    mark = watch.mark()
    _probe(procs, lab["intruder"], "intruder", "--frames", "10", "--hold", "1.5")
    _probe(procs, lab["sensor"], "sensor", "--frames", "10", "--hold", "1.5")
    # sensor -> hub (TLS), hub -> gpu echo (TLS), gpu -> hub: the frames crossed both TLS links
    watch.wait(lambda ev: len(data(ev, "camera.stereo", "sensor")) == 10
               and len(data(ev, "dropped", "sensor")) == 10, 20, "sensor frames and their echo", mark)
    assert alive(watch.since(mark), "probe", "put", instance="sensor")
    seen = watch.since(mark)
    assert not data(seen, "camera.stereo", "intruder") and not data(seen, "dropped", "intruder")
    assert not alive(seen, "probe", "put", instance="intruder"), "the foreign node's token reached the fleet"


def test_acl_config_only_from_the_gateway_node_and_camera_frames_only_from_the_camera_node(secure_fleet):
    lab, procs, watch, echo = secure_fleet
    # config updates: the hub refuses them from the sensor's link, gpu's router from its own processes
    (from_sensor,) = _probe(procs, lab["sensor"], "sensor-cfg", "--query-config", "echo", "--gain", "4")
    (from_gpu,) = _probe(procs, lab["gpu"], "gpu-cfg", "--query-config", "echo", "--gain", "5")
    assert from_sensor["acks"] == [] and from_gpu["acks"] == []
    (from_central,) = _probe(procs, lab["central"], "central-cfg", "--query-config", "echo", "--gain", "3")
    assert from_central["acks"] == [{"accepted": True, "gain": 3.0}], "the gateway node's update must pass"

    mark = watch.mark()
    _probe(procs, lab["gpu"], "gpu-cam", "--frames", "10")
    _probe(procs, lab["central"], "central-cam", "--frames", "10")
    _probe(procs, lab["sensor"], "sensor-cam", "--frames", "10")
    watch.wait(lambda ev: len(data(ev, "dropped", "sensor-cam")) == 10, 20, "the camera node's frames", mark)
    seen = watch.since(mark)
    for source in ("gpu-cam", "central-cam"):
        assert not data(seen, "camera.stereo", source), f"camera frames from {source} were delivered"
        assert not data(seen, "dropped", source), f"camera frames from {source} reached the gpu echo"
    assert echo.poll() is None


# ---- the real pipeline over three nodes ------------------------------------------------------------------
def _uon_model(tmp_path) -> str:
    """The shipped model, else an untrained export: this test is about the transport, not the weights."""
    from services.uon.config import DEFAULT_MODEL, resolve_model_path

    model = resolve_model_path(DEFAULT_MODEL)
    if model.exists():
        return str(model)
    torch = pytest.importorskip("torch", reason=f"no UON model at {model} and no torch to export one")
    from services.uon.export import export_onnx
    from services.uon.nets import UonFast

    torch.manual_seed(0)
    return str(export_onnx(UonFast().eval(), tmp_path / "uon-untrained.onnx"))


CENTRAL = ["router", "fusion", "gateway"]
SENSOR = ["router", "camera", "stereo", "fpht"]
GPU = ["router", "uon"]
SENSOR_SERVICES = ["camera", "stereo", "fpht"]
ALL_SERVICES = ["camera", "stereo", "fpht", "uon", "fusion"]


@pytest.mark.slow
@pytest.mark.parametrize("secure", [False, True], ids=["tcp", "mtls-acl"])
def test_pipeline_on_three_nodes_survives_a_pulled_cable(request, tmp_path_factory, tmp_path, secure):
    lab, procs = make_lab(request, tmp_path_factory, ["central", "sensor", "gpu"])
    security = {}
    if secure:  # the shipped per-node configs: mutual TLS between nodes and the fleet's access control
        from services.deploy.certs import NodeSpec, make_fleet
        from tests.deploy.fleet import ZENOH

        certs = make_fleet(tmp_path / "tls", [NodeSpec.parse(f"central={lab['central'].address}"),
                                              NodeSpec.parse("sensor"), NodeSpec.parse("gpu")])
        security = {"scheme": "tls", "router_config": lambda node: ZENOH / f"router-{node}.json5",
                    "tls": lambda node: {"root_ca": certs.ca_cert, "certificate": certs.cert(node),
                                         "private_key": certs.key(node)}}
    extra = {
        "central": f'\n[gateway]\nhttp = "{GATEWAY_HTTP}"\nstate_dir = "{tmp_path / "gateway"}"\n',
        # small, slow frames: the point is the transport, on a 2-core machine
        "sensor": ('\n[service.camera]\nset = ["synth_width=256", "synth_height=128", "rate_hz=2", '
                   f'"synth_frames=3", "cache_dir=\\"{tmp_path / "synth"}\\""]\n'
                   '\n[service.stereo]\nset = ["processing_width=256"]\n'),
        "gpu": ('\n[service.uon]\nset = ["input_width=256", "intra_op_threads=1", '
                f'"model_path=\\"{_uon_model(tmp_path)}\\""]\n'),
    }
    profiles = star_profiles(lab, tmp_path, hub="central", services={"central": CENTRAL, "sensor": SENSOR, "gpu": GPU},
                             extra=extra, **security)
    for node in ("central", "sensor", "gpu"):
        start_profile(procs, lab, node, profiles[node])
    status = Watcher(procs.start(lab["central"], "poll", "-m", "tests.deploy.poll_status",
                                 f"http://{GATEWAY_HTTP}/status", stdout_pipe=True))

    def ups(ev):
        return [e for e in ev if e["event"] == "status"]

    def all_up(ev, names):
        return bool(ups(ev)) and all(ups(ev)[-1]["up"].get(n) for n in names)

    status.wait(lambda ev: all_up(ev, ALL_SERVICES), 120, "every service up at the gateway")
    mark = status.mark()
    status.wait(lambda ev: len({e["fused_frames"] for e in ups(ev)}) >= 3, 60, "fused frames arriving", mark)
    others = [p for name, p in procs.procs if not name.startswith("sensor-")]

    mark = status.mark()
    lab.unplug("sensor")
    down_after = status.wait(lambda ev: bool(ups(ev)) and not any(ups(ev)[-1]["up"].get(n) for n in SENSOR_SERVICES)
                             and all(ups(ev)[-1]["up"].get(n) for n in ("uon", "fusion")),
                             LINK_LOSS_BOUND_S + 4, "sensor services down, the others up", mark)
    assert down_after <= LINK_LOSS_BOUND_S

    mark = status.mark()
    lab.plug("sensor")
    status.wait(lambda ev: all_up(ev, ALL_SERVICES), 60, "every service up again", mark)
    first = ups(status.since(mark))[-1]["fused_frames"]
    status.wait(lambda ev: ups(ev)[-1]["fused_frames"] >= first + 2, 60, "fused frames again", mark)
    assert all(p.poll() is None for p in others), "recovery must not restart the other nodes' processes"
    assert all(p.poll() is None for _, p in procs.procs), "no process may have died"
    print(f"sensor services down at the gateway {down_after:.2f}s after the cable went")
