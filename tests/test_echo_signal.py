"""The echo settings' checks and the chirp: its length, its fades, and where its energy
lies (numpy's FFT, and the sweep's local frequency from its zero crossings)."""
import numpy as np
import pytest

from crjax.echo.signal import EchoConfig, chirp


def test_the_chirp_sweeps_from_f0_to_f1_in_its_length():
    cfg = EchoConfig()
    x = chirp(cfg)
    assert x.shape == (round(0.003 * 44100),) and x.dtype == np.float32
    assert abs(x[0]) < 1e-6 and abs(x[-1]) < 0.05 and np.abs(x).max() <= 1.0
    spec = np.abs(np.fft.rfft(x, 1 << 16)) ** 2
    f = np.fft.rfftfreq(1 << 16, 1 / cfg.fs)
    assert spec[(f >= 20) & (f <= 20000)].sum() / spec.sum() > 0.98
    # the local frequency rises: zero crossings per second in the last fifth of the
    # sweep (where an exponential sweep spends its top octaves) against the first fifth
    cross = np.flatnonzero(np.diff(np.signbit(x)))
    n = len(x)
    late = ((cross > 0.8 * n).sum()) / (0.2 * cfg.chirp_s) / 2
    early = ((cross < 0.2 * n).sum() + 1) / (0.2 * cfg.chirp_s) / 2
    assert late > 8000 > 1000 > early
    assert EchoConfig().samples == round(0.060 * 44100)


@pytest.mark.parametrize("kw, words", [
    (dict(fs=32000), "cannot hold the chirp's 20000 Hz"),
    (dict(f0=500.0, f1=400.0), "the sweep must rise"),
    (dict(chirp_s=0.07), "must be shorter than the recording"),
    (dict(ear_spacing=-0.2), "ear_spacing must be a positive number"),
    (dict(max_order=0), "max_order must be a positive integer"),
    (dict(rays=2.5), "rays must be a positive integer"),
])
def test_bad_settings_are_refused_with_the_reason(kw, words):
    with pytest.raises(ValueError, match=words):
        EchoConfig(**kw)
