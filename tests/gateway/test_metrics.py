"""The Prometheus text writer."""

from __future__ import annotations

import math

from services.gateway.metrics import Exposition, Histogram


def test_histogram_buckets_are_cumulative_with_sum_and_count():
    h = Histogram((10.0, 100.0))
    for v in (1.0, 10.0, 50.0, 500.0, math.nan):
        h.observe(v)
    ex = Exposition()
    ex.histogram("lat_ms", "latency", h, stream="a")
    ex.sample("drops_total", "counter", "drops", 3, stage="x", reason='say "hi"\n')
    text = ex.render()
    assert '# TYPE lat_ms histogram' in text
    assert 'lat_ms_bucket{le="10.0",stream="a"} 2' in text
    assert 'lat_ms_bucket{le="100.0",stream="a"} 3' in text
    assert 'lat_ms_bucket{le="+Inf",stream="a"} 4' in text
    assert 'lat_ms_sum{stream="a"} 561.0' in text and 'lat_ms_count{stream="a"} 4' in text
    assert 'drops_total{reason="say \\"hi\\"\\n",stage="x"} 3' in text
    assert text.count("# HELP lat_ms ") == 1 and text.endswith("\n")
