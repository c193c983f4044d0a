import pytest

from server.view.playback import Playback


def test_play_pause_seek_speed_loop():
    p = Playback(samples=101, rate_hz=50.0)  # 2 s
    assert p.advance(0.5) == 0  # paused: nothing moves
    p.playing = True
    assert p.advance(0.5) == 25
    p.set_speed(2.0)
    assert p.advance(0.5) == 75
    p.advance(1.0)  # past the end: loops
    assert p.playing and p.index == 75
    p.loop = False
    p.advance(5.0)
    assert not p.playing and p.index == 100
    p.seek(-3)
    assert p.index == 0
    p.seek(99)
    assert p.time_s == p.duration_s == 2.0
    with pytest.raises(ValueError, match="speed"):
        p.set_speed(8.0)
