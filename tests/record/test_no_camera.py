"""`lostcargo up --no-camera`: every service but the camera, so a replay can feed the pipeline."""

from __future__ import annotations

import argparse

from services.up.command import add_arguments, build_children, chosen_services

BUILT = ["camera", "stereo", "uon", "fpht", "fusion"]


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


def test_no_camera_starts_the_rest_and_the_gateway_does_not_wait_for_a_camera():
    args = _args("--no-camera", "--hub", "tcp/127.0.0.1:7999")
    services = chosen_services(args, BUILT)
    assert services == ["stereo", "uon", "fpht", "fusion"]
    kids = build_children(args, services, "INFO")
    assert [k.name for k in kids] == ["router", "stereo", "uon", "fpht", "fusion", "gateway"]
    assert "camera" not in kids[-1].argv
    assert chosen_services(_args(), BUILT) == BUILT
    assert chosen_services(_args("--no-camera", "--only", "camera", "--only", "fusion"), BUILT) == ["fusion"]
