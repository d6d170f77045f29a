"""The namespace lab itself, and the network bench that runs on it (its accounting, not its timings)."""

from __future__ import annotations

import subprocess

import pytest

from services.deploy.netns import Lab, unavailable_reason

pytestmark = pytest.mark.integration


@pytest.fixture
def lab():
    reason = unavailable_reason()
    if reason:
        pytest.skip(f"needs network namespaces: {reason}")
    made = Lab.create(["a", "b"])
    yield made
    made.destroy()


def _reach(lab, src, dst) -> bool:
    probe = f"import socket; s=socket.socket(); s.settimeout(1); print(s.connect_ex(('{lab[dst].address}', 9)))"
    out = subprocess.run([*lab[src].exec_prefix(), "python3", "-c", probe], capture_output=True, text=True).stdout
    return out.strip() == "111"  # refused = the packet got there and back (nothing listens on port 9)


def test_nodes_reach_each_other_until_unplugged_and_again_after(lab):
    assert _reach(lab, "a", "b")
    lab.unplug("b")
    assert not _reach(lab, "a", "b")
    lab.plug("b")
    assert _reach(lab, "a", "b")


def test_destroy_removes_every_namespace():
    if unavailable_reason():
        pytest.skip("needs network namespaces")
    made = Lab.create(["x"])
    names = [made.switch, made["x"].netns]
    made.destroy()
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not any(n in listed for n in names)


def test_lab_refuses_duplicate_names():
    with pytest.raises(ValueError):
        Lab.create(["a", "a"])


@pytest.mark.slow
def test_network_bench_delivers_every_frame_over_tcp_and_tls():
    if unavailable_reason():
        pytest.skip("needs network namespaces")
    from services.deploy.bench import bench_network

    figures = bench_network(frames_paced=12, frames_flood=10)
    for variant in ("tcp", "tls"):
        f = figures[variant]
        assert f["paced_frames_received"] == f["paced_frames_sent"] == 12
        assert f["flood_frames_received"] == f["flood_frames_sent"] == 10
        assert f["hop_p50_ms"] > 0 and f["throughput_mb_s"] > 0


def test_the_skip_reason_names_what_is_missing(monkeypatch):
    import services.deploy.netns as netns

    monkeypatch.setattr(netns.shutil, "which", lambda name: None)
    assert "'ip' binary" in unavailable_reason()
    monkeypatch.setattr(netns.shutil, "which", lambda name: "/usr/sbin/ip")
    monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
    assert "root" in unavailable_reason()
