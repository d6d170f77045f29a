"""Camera service configuration."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, field_validator

from proto.streams import CAMERA_RATE_HZ


class CameraConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    source: str = Field("synth", description="synth | laf:DIR[:split]")
    rate_hz: float = Field(CAMERA_RATE_HZ, gt=0.0, le=100.0, description="frames published per second")
    loop: bool = Field(True, description="start over at the end of the source")
    ground_truth: bool = Field(True, description="attach labels / instances / disparity when the source has them")
    synth_frames: int = Field(24, ge=1, le=10000, description="synthetic frames rendered ahead into the cache")
    synth_seed: int = Field(777000, ge=0, description="seed of the live synthetic scenes (not a train/test seed)")
    synth_width: int = Field(1024, ge=64, le=4096)
    synth_height: int = Field(512, ge=32, le=2048)
    synth_workers: int = Field(1, ge=1, le=16, description="render processes filling the cache")
    cache_dir: str = Field("", description="where synthetic frames are cached (default: <state dir>/synth-cache)")

    @field_validator("source")
    @classmethod
    def _source(cls, v: str) -> str:
        if v != "synth" and not v.startswith("laf:"):
            raise ValueError("source must be 'synth' or 'laf:DIR[:split]'")
        if v.startswith("laf:") and not v[4:]:
            raise ValueError("laf: source needs a directory, e.g. laf:/data/lostandfound:test")
        return v
