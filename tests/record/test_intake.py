"""The recorder's intake: bounded in bytes, never blocking the bus, every loss counted."""

from __future__ import annotations

from services.record.record_command import Intake


def test_a_full_buffer_drops_and_counts_instead_of_holding_the_bus_back():
    intake = Intake(max_bytes=250)
    assert intake.offer("camera.stereo", "k", bytes(100), 1)
    assert intake.offer("camera.stereo", "k", bytes(100), 2)
    assert not intake.offer("camera.stereo", "k", bytes(100), 3)
    assert not intake.offer("uon.heatmap", "h", bytes(100), 4)
    assert intake.dropped == {"camera.stereo": 1, "uon.heatmap": 1}
    assert intake.get(0.0)[3] == 1
    assert intake.offer("fusion.stixels", "f", bytes(100), 5)  # room again once the writer took one


def test_one_message_larger_than_the_buffer_still_goes_through_when_nothing_waits():
    intake = Intake(max_bytes=10)
    assert intake.offer("camera.stereo", "k", bytes(1000), 1)
    assert intake.get(0.0)[2] == bytes(1000)
    assert intake.get(0.0) is None


def test_close_hands_back_what_is_queued_and_refuses_the_rest():
    intake = Intake(max_bytes=1000)
    intake.offer("camera.stereo", "k", b"a", 1)
    intake.offer("camera.stereo", "k", b"b", 2)
    assert [item[2] for item in intake.close()] == [b"a", b"b"]
    assert not intake.offer("camera.stereo", "k", b"c", 3)
    assert intake.lost_at_stop == 1 and not intake.dropped
