"""The SQLite config store: what is accepted stays, newest first, across reopening."""

from __future__ import annotations

from services.gateway.store import ConfigStore


def test_latest_history_and_revisions_survive_reopening(tmp_path):
    path = tmp_path / "s" / "gateway.sqlite"
    store = ConfigStore(path)
    assert store.latest("fusion") is None and store.next_revision("fusion") == 1
    store.add("fusion", 1, {"p_thresh": 0.6}, {"p_thresh": 0.6}, ["b", "a"], "r1")
    store.add("stereo", 1, {"block_size": 7}, {"block_size": 7}, ["s"], "r2")
    store.add("fusion", 2, {"p_thresh": 0.8}, {"p_thresh": 0.8}, ["a"], "r3")
    store.close()

    again = ConfigStore(path)
    latest = again.latest("fusion")
    assert (latest.revision, latest.config, latest.request_id) == (2, {"p_thresh": 0.8}, "r3")
    assert again.next_revision("fusion") == 3 and again.next_revision("stereo") == 2
    assert [r.request_id for r in again.history()] == ["r3", "r2", "r1"]
    assert [r.revision for r in again.history("fusion")] == [2, 1]
    assert again.history("fusion", limit=1)[0].revision == 2
    assert again.history(service="fusion")[1].acked_by == ["a", "b"]
    again.close()
