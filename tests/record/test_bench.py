"""The `lostcargo bench record` section measures every compression (figures are not judged here)."""

from __future__ import annotations

from services.record.bench import bench_record
from services.record.writer import COMPRESSIONS


def test_the_section_reports_each_compression():
    figures = bench_record(width=128, repeats=2)
    for comp in COMPRESSIONS:
        assert figures[f"{comp}_add_ms"] > 0 and figures[f"{comp}_file_mb_per_frame"] > 0
    assert figures["zstd_file_mb_per_frame"] < figures["none_file_mb_per_frame"]
