import numpy as np
import pytest

from dyad.corpus import AudioChannel, CorpusError, Dialog, Event, Speaker, Turn
from dyad.timebase import frame_end_times, interval_mask, n_frames


def test_event_rejects_inverted_and_negative():
    with pytest.raises(CorpusError, match="inverted"):
        Event("laugh", 2.0, 1.0)
    with pytest.raises(CorpusError, match="negative"):
        Turn(-0.5, 1.0)


def test_dialog_partner_and_lazy_audio():
    calls = []

    def loader():
        calls.append(1)
        return np.zeros(16000, dtype=np.float64)

    a = Speaker("A", "F", audio=AudioChannel(loader, duration=1.0))
    b = Speaker("B", "M")
    d = Dialog("d1", "s1", (a, b), 1.0)
    assert d.partner("A") is b and d.partner(1) is a
    assert not a.audio.loaded and calls == []
    assert a.audio.samples.dtype == np.float32 and calls == [1]
    with pytest.raises(CorpusError):
        Dialog("d2", "s1", (a, Speaker("A", "M")), 1.0)


def test_timebase_frames_and_masks():
    assert n_frames(1.0) == 40 and n_frames(0.0249) == 0
    np.testing.assert_allclose(frame_end_times(3), [0.025, 0.05, 0.075])
    m = interval_mask([(0.0, 0.05), (0.101, 0.102)], 8)
    # [0, .05) covers midpoints of frames 0 and 1; the tiny interval still marks frame 4.
    assert m.tolist() == [True, True, False, False, True, False, False, False]
