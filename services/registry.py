"""The processes of lostcargo, declared as data: name → node class, and what `up` starts."""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    target: str  # "module:Class" of a Service subclass
    required: bool = True  # /readyz waits for it


PROCESSES: dict[str, ProcessSpec] = {
    p.name: p
    for p in [
        ProcessSpec("camera", "services.camera.node:CameraNode"),
        ProcessSpec("stereo", "services.stereo.node:StereoNode"),
        ProcessSpec("uon", "services.uon.node:UonNode"),
        ProcessSpec("fpht", "services.fpht.node:FphtNode"),
        ProcessSpec("fusion", "services.fusion.node:FusionNode"),
    ]
}


def load_node(name: str):
    """The Service class of process ``name``; a clear error when it is unknown."""
    try:
        spec = PROCESSES[name]
    except KeyError:
        raise KeyError(f"unknown service {name!r}; known: {', '.join(PROCESSES)}") from None
    module, _, cls = spec.target.partition(":")
    return getattr(importlib.import_module(module), cls)


