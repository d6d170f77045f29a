"""The service runtime's newest-wins inbox: an overwritten frame is reported, an overwritten
bookkeeping message only counted."""

from proto import messages as m
from proto.schema import encode
from services.common.runtime import Input, _Inbox


def _dropped(fid: int) -> bytes:
    return encode(m.FrameDropped(header=m.Header("t", fid, 1), stage="fusion", reason="deadline"))


def test_an_overwritten_frame_is_reported_with_its_header():
    inbox = _Inbox([Input("camera.stereo", depth=1)])
    inbox.put("camera.stereo", _dropped(1), "k")  # any message with a header stands in for a frame
    inbox.put("camera.stereo", _dropped(2), "k")
    assert inbox.skipped["camera.stereo"] == 1
    ((stream, header),) = inbox.overwritten
    assert stream == "camera.stereo" and header.frame_id == 1


def test_an_overwritten_bookkeeping_message_is_counted_not_reported():
    """Stereo hears the fusion's drop records to keep books on frames in flight: losing one under
    overload is not a frame stereo gave up (it would be a drop record of a drop record)."""
    inbox = _Inbox([Input("dropped", depth=1, frames=False)])
    inbox.put("dropped", _dropped(1), "k")
    inbox.put("dropped", _dropped(2), "k")
    assert inbox.skipped["dropped"] == 1 and not inbox.overwritten
    stream, payload, _ = inbox.get(0.1)
    assert stream == "dropped" and payload == _dropped(2)
