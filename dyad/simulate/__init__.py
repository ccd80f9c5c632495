"""The simulated dyad: the platform's embedded default corpus and its ground-truth oracle.

- :class:`SimConfig`: the generative model's parameters (``docs/simulator.md``).
- :func:`simulate_corpus`: write a corpus (generic or IEMOCAP layout) plus latent state.
- :func:`record_corpus`: the same dialogs in memory, latent-only (no audio): fast statistics.
- reader ``"simulated"``: ``read_corpus("simulated", root=...)``.
- :class:`InteractivePartner`: the step API (``step``, ``restore``, ``history_events``).
- :mod:`dyad.simulate.calibration`: reference policies and ground-truth returns.
"""

from dyad.simulate.config import SimConfig, SimulateAppConfig, SimulatedCorpusConfig, sim_config_from
from dyad.simulate.partner import InteractivePartner, SimStep
from dyad.simulate.recording import Recording, record_dialog
from dyad.simulate.writer import record_corpus, simulate_corpus

__all__ = [
    "SimConfig", "SimulateAppConfig", "SimulatedCorpusConfig", "sim_config_from", "InteractivePartner", "SimStep",
    "Recording", "record_dialog", "record_corpus", "simulate_corpus",
]
