import pytest

from proto import streams


def test_keys_from_the_table():
    assert streams.key("ego", "camera.stereo") == "lostcargo/ego/camera/stereo"
    assert streams.key("car7", "status", service="fpht", instance="n1-42") == "lostcargo/car7/status/fpht/n1-42"
    assert streams.pattern("ego", "status") == "lostcargo/ego/status/*/*"
    assert streams.parse("ego", "alive", "lostcargo/ego/alive/uon/x-1") == {"service": "uon", "instance": "x-1"}


def test_bad_keys_are_refused():
    with pytest.raises(KeyError, match="needs"):
        streams.key("ego", "status", service="x")
    with pytest.raises(ValueError, match="may only hold"):
        streams.key("ego", "config", service="a/b")
    with pytest.raises(KeyError, match="unknown stream"):
        streams.key("ego", "nope")


def test_health_from_the_expected_rate():
    rate = streams.stream("camera.stereo").rate_hz
    assert streams.health("camera.stereo", 0.1, rate) == {"alive": True, "rate_ok": True}
    assert streams.health("camera.stereo", 0.1, rate * 0.5) == {"alive": True, "rate_ok": False}
    assert streams.health("camera.stereo", 10 * 2 / rate, rate)["alive"] is False
    assert streams.health("camera.stereo", None, None) == {"alive": False, "rate_ok": False}
