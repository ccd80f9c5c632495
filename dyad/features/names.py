"""Names of the 19 frame-level descriptors and the 209 state dimensions, in order."""

from __future__ import annotations

from dyad.features.config import FeatureConfig

#: The 11 functionals of the paper, in the paper's order.
FUNCTIONALS: tuple[str, ...] = (
    "mean",
    "std",
    "skewness",
    "kurtosis",
    "range",
    "min",
    "max",
    "q1",
    "q3",
    "median",
    "iqr",
)

_PITCH_UNIT = {"semitone": "st", "log": "logHz", "hz": "Hz"}


def descriptor_names(cfg: FeatureConfig | None = None) -> list[str]:
    """The frame-level descriptors: MFCCs, intensity, pitch, confidence, then their deltas.

    Examples:
        >>> descriptor_names()[:2], descriptor_names()[-3:]
        (['mfcc1', 'mfcc2'], ['d_intensity_db', 'd_pitch_st', 'd_pitch_conf'])
    """
    cfg = FeatureConfig.coerce(cfg)
    first = 0 if cfg.include_c0 else 1
    mfcc = [f"mfcc{k}" for k in range(first, first + cfg.n_mfcc)]
    pitch = f"pitch_{_PITCH_UNIT[cfg.pitch_scale]}"
    prosody = ["intensity_db", pitch, "pitch_conf"]
    return mfcc + prosody + [f"d_{p}" for p in prosody]


def feature_names(cfg: FeatureConfig | None = None) -> list[str]:
    """All state dimensions, descriptor-major: ``<descriptor>__<functional>``.

    Column ``11 * i + j`` of :func:`dyad.features.extract_features` is functional ``j`` of
    descriptor ``i``.

    Examples:
        >>> names = feature_names()
        >>> len(names), names[0], names[-1]
        (209, 'mfcc1__mean', 'd_pitch_conf__iqr')
    """
    return [f"{d}__{f}" for d in descriptor_names(cfg) for f in FUNCTIONALS]
