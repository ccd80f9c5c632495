"""Recorded dyads: the corpus model and its readers."""

from dyad.corpus.errors import AudioError, CorpusError, ParseError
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

__all__ = [
    "AudioChannel", "AudioError", "Corpus", "CorpusError", "Dialog", "Event", "HeadMotion",
    "KNOWN_EVENT_TYPES", "ParseError", "SAMPLE_RATE", "Skip", "Speaker", "Turn",
    "available_readers", "read_corpus", "register_reader",
]
