"""Recorded dyads: the corpus model and its readers.

The model and the registry import eagerly; readers, audio I/O and configs on first use
(``from dyad.corpus import read_generic`` works, but ``import dyad.corpus`` stays cheap).
"""

from importlib import import_module
from typing import Any

from dyad.corpus.errors import AudioError, CorpusError, MissingDependencyError, ParseError
from dyad.corpus.model import (
    KNOWN_EVENT_TYPES,
    SAMPLE_RATE,
    AudioChannel,
    Corpus,
    Dialog,
    Event,
    HeadMotion,
    Skip,
    Speaker,
    Turn,
)
from dyad.corpus.registry import available_readers, read_corpus, register_reader

_LAZY = {
    "read_generic": "dyad.corpus.generic",
    "read_iemocap": "dyad.corpus.iemocap",
    "write_generic": "dyad.corpus.writer",
    "load_wav": "dyad.corpus.audio",
    "write_wav": "dyad.corpus.audio",
    "wav_info": "dyad.corpus.audio",
    "AnnotationConfig": "dyad.corpus.config",
    "GenericConfig": "dyad.corpus.config",
    "IemocapConfig": "dyad.corpus.config",
    "read_corpus_from_config": "dyad.corpus.config",
    "CorpusWarning": "dyad.corpus.skiplog",
    "detect_reader": "dyad.corpus.layout",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'dyad.corpus' has no attribute {name!r}")


__all__ = [
    "AudioChannel", "AudioError", "Corpus", "CorpusError", "Dialog", "Event", "HeadMotion",
    "KNOWN_EVENT_TYPES", "MissingDependencyError", "ParseError", "SAMPLE_RATE", "Skip", "Speaker", "Turn",
    "available_readers", "read_corpus", "register_reader", *_LAZY,
]
