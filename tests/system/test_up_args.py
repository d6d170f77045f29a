"""How `lostcargo up` turns its flags into child command lines."""

from __future__ import annotations

import argparse

import pytest

from services.common.runtime import DEFAULT_THREADS, process_threads, thread_env
from services.up.command import add_arguments, build_children, parse_endpoint, service_sets


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


def test_children_are_hub_first_services_then_gateway():
    args = _args("--hub", "tcp/127.0.0.1:7999", "--http", "127.0.0.1:9000", "--state-dir", "/tmp/s",
                 "--source", "laf:/data/laf", "--set", "camera.rate_hz=5", "--set", "fusion.p_thresh=0.6")
    kids = build_children(args, ["camera", "fusion"], "INFO")
    assert [k.name for k in kids] == ["router", "camera", "fusion", "gateway"]
    router, camera, fusion, gateway = kids
    assert router.argv[-3:] == ["router", "--listen", "tcp/127.0.0.1:7999"] and router.ready is not None
    assert camera.argv[camera.argv.index("service"):] == [
        "service", "camera", "--connect", "tcp/127.0.0.1:7999", "--source", "laf:/data/laf", "--loop",
        "--set", "rate_hz=5"]
    assert fusion.argv[-2:] == ["--set", "p_thresh=0.6"]
    assert gateway.argv[gateway.argv.index("gateway"):] == [
        "gateway", "--connect", "tcp/127.0.0.1:7999", "--http", "127.0.0.1:9000", "--state-dir", "/tmp/s",
        "--require", "camera", "--require", "fusion"]
    # the state dir, and every child's thread pools sized from one place (services.common.runtime)
    assert all(k.env == {"LOSTCARGO_STATE_DIR": "/tmp/s", **thread_env()} for k in kids)
    assert kids[1].env["OMP_NUM_THREADS"] == str(process_threads())


def test_thread_pools_follow_one_setting(monkeypatch):
    monkeypatch.setenv("LOSTCARGO_THREADS", "2")
    assert process_threads() == 2 and thread_env()["NUMBA_NUM_THREADS"] == "2"
    monkeypatch.setenv("LOSTCARGO_THREADS", "0")  # the libraries' own defaults: nothing is set
    assert thread_env() == {}
    monkeypatch.setenv("LOSTCARGO_THREADS", "two")
    with pytest.raises(ValueError, match="LOSTCARGO_THREADS"):
        process_threads()
    monkeypatch.delenv("LOSTCARGO_THREADS")
    assert process_threads() == DEFAULT_THREADS


def test_bad_flags_are_named():
    with pytest.raises(ValueError, match="SERVICE.FIELD=JSON"):
        service_sets(["rate_hz=5"], ["camera"])
    with pytest.raises(ValueError, match="'uon' is not started"):
        service_sets(["uon.model_path=x"], ["camera"])
    with pytest.raises(ValueError, match="tcp/HOST:PORT"):
        parse_endpoint("127.0.0.1:7447")
    assert parse_endpoint("tcp/127.0.0.1:7447") == ("127.0.0.1", 7447)
