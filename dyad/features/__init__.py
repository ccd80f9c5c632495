"""The paper's 209-dim causal speech state, batch and streaming.

19 frame descriptors (13 MFCCs, intensity, pitch, pitch confidence, backward deltas of the
last three) every 25 ms over a 40 ms Hamming window, summarised by 11 functionals over the
past second. See ``docs/features.md``.
"""

from dyad.features.batch import extract_features
from dyad.features.cache import cached_features
from dyad.features.config import FeatureConfig, config_hash
from dyad.features.names import FUNCTIONALS, descriptor_names, feature_names
from dyad.features.normalise import Standardizer
from dyad.features.streaming import MultiStreamExtractor, StreamingExtractor

__all__ = [
    "FUNCTIONALS",
    "FeatureConfig",
    "MultiStreamExtractor",
    "Standardizer",
    "StreamingExtractor",
    "cached_features",
    "config_hash",
    "descriptor_names",
    "extract_features",
    "feature_names",
]
