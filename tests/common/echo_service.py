"""A minimal service used by the runtime tests: counts stereo frames, republishes their headers as drops.

Run as ``python -m tests.common.echo_service --connect E`` (it is a real process on the bus).
"""

from __future__ import annotations

import argparse

from pydantic import BaseModel, Field

from proto import messages as m
from services.common.bus import add_bus_arguments, open_session, options_from_args
from services.common.runtime import Input, Service, run_service


class EchoConfig(BaseModel):
    gain: float = Field(1.0, ge=0.0, le=10.0)
    refuse_gain: float = Field(-1.0, description="a gain value on_config refuses, to test refusal")


class EchoNode(Service):
    name = "echo"
    config_model = EchoConfig
    inputs = [Input("camera.stereo", depth=4)]

    def on_config(self, new: EchoConfig) -> None:
        if new.gain == 7.0:
            raise ValueError("gain 7 is refused by the node")

    def handle(self, stream: str, msg: m.StereoFrame) -> None:
        self.drop(msg.header, f"echo gain={self.config.gain}")


def main() -> int:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    opts = options_from_args(parser.parse_args())
    return run_service(EchoNode(open_session(opts), vehicle=opts.vehicle, instance="t1"))


if __name__ == "__main__":
    raise SystemExit(main())
