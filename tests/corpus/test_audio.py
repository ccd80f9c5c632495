"""Audio loading: 16 kHz mono, resampling with the original rate recorded, bad files, atomic writes."""

import os

import numpy as np
import pytest
import soundfile as sf

from dyad.corpus import AudioError
from dyad.corpus.audio import channel_from_file, load_wav, wav_info, write_wav


def _tone(rate, seconds, freq=440.0):
    t = np.arange(int(rate * seconds)) / rate
    return (0.5 * np.sin(2 * np.pi * freq * t)).astype(np.float32)


def test_mono_and_stereo_channels(tmp_path):
    x = _tone(16000, 0.5)
    stereo = np.stack([x, -0.25 * x], axis=1)
    p = write_wav(tmp_path / "s.wav", stereo)
    info = wav_info(p)
    assert (info.channels, info.rate, info.frames) == (2, 16000, 8000)
    y0, r = load_wav(p, channel=0)
    y1, _ = load_wav(p, channel=1)
    mix, _ = load_wav(p)
    assert r == 16000 and y0.dtype == np.float32 and y0.shape == (8000,)
    np.testing.assert_allclose(y0, x, atol=1e-4)
    np.testing.assert_allclose(y1, -0.25 * x, atol=1e-4)
    np.testing.assert_allclose(mix, 0.375 * x, atol=1e-4)
    with pytest.raises(AudioError, match=r"s\.wav.*channel 2"):
        load_wav(p, channel=2)


def test_other_rate_is_resampled_and_recorded(tmp_path):
    p = write_wav(tmp_path / "a44.wav", _tone(44100, 1.0, 1000.0), rate=44100)
    y, rate = load_wav(p)
    assert rate == 44100
    assert abs(len(y) - 16000) <= 1
    # the 1 kHz tone survives resampling: dominant frequency of the 16 kHz signal
    spec = np.abs(np.fft.rfft(y[1000:15000]))
    freq = np.argmax(spec) * 16000 / len(y[1000:15000])
    assert abs(freq - 1000.0) < 5.0
    ch = channel_from_file(wav_info(p), None)
    assert not ch.loaded and ch.original_rate == 44100 and ch.duration == pytest.approx(1.0)
    assert len(ch.samples) == 16000 and ch.loaded


def test_truncated_wav_names_the_file(tmp_path):
    p = write_wav(tmp_path / "cut.wav", _tone(16000, 1.0))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(AudioError, match=r"cut\.wav.*truncated"):
        wav_info(p)
    with pytest.raises(AudioError, match=r"cut\.wav"):
        load_wav(p)


def test_corrupt_and_missing_wav(tmp_path):
    p = tmp_path / "junk.wav"
    p.write_bytes(b"RIFF\x10\x00\x00\x00WAVEjunkjunkjunk")
    with pytest.raises(AudioError, match=r"junk\.wav"):
        wav_info(p)
    q = tmp_path / "noise.wav"
    q.write_bytes(os.urandom(2000))
    with pytest.raises(AudioError, match=r"noise\.wav"):
        load_wav(q)
    with pytest.raises(AudioError, match=r"absent\.wav.*not found"):
        load_wav(tmp_path / "absent.wav")


def test_write_wav_is_atomic(tmp_path, monkeypatch):
    dest = tmp_path / "out" / "x.wav"
    write_wav(dest, _tone(16000, 0.1))
    before = dest.read_bytes()

    def boom(path, *a, **k):
        with open(path, "wb") as f:
            f.write(b"RIFF partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(sf, "write", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_wav(dest, _tone(16000, 0.2))
    assert dest.read_bytes() == before  # the old file is untouched
    assert sorted(p.name for p in dest.parent.iterdir()) == ["x.wav"]  # no temp file left


def test_write_wav_int16_and_clipping(tmp_path):
    p = write_wav(tmp_path / "c.wav", np.array([0.0, 2.0, -2.0, 0.5], np.float32))
    assert sf.info(str(p)).subtype == "PCM_16"
    y, _ = load_wav(p)
    np.testing.assert_allclose(y, [0.0, 1.0, -1.0, 0.5], atol=1e-4)


def test_lazy_channel_pickles(tmp_path):
    import pickle

    p = write_wav(tmp_path / "s.wav", np.stack([_tone(16000, 0.5), np.zeros(8000, np.float32)], axis=1))
    ch = channel_from_file(wav_info(p), 0, n_samples=9000)  # padded to the dialog length
    clone = pickle.loads(pickle.dumps(ch))
    assert not clone.loaded and clone.channel == 0 and clone.source == p
    assert len(clone.samples) == 9000 and np.all(clone.samples[8000:] == 0)
    np.testing.assert_allclose(clone.samples[:8000], _tone(16000, 0.5), atol=1e-4)
