"""The small built-in dialog that ``DyadParallelEnv()`` replays when given no arguments.

A 20 s dialog of the simulated dyad (:mod:`dyad.simulate`, seed 0, dialog 15), played once through the
interactive partner with the behaviour policy (which reproduces the recording), turned into
arrays by the real stages: batch features of each microphone channel, pace rewards, labels of
the default action space. The arrays are cached under ``$DYAD_CACHE/builtin`` (default
``~/.cache/dyad/builtin``), written atomically, so later envs start at once.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dyad.atomic import atomic_write
from dyad.mdp.tuples import DialogArrays

#: Length of the built-in dialog in seconds.
BUILTIN_DURATION_S = 20.0
BUILTIN_SEED = 0
#: Which simulated dialog, by a fixed rule: the **lowest** dialog index of seed ``BUILTIN_SEED``
#: in which both speakers laugh within ``BUILTIN_DURATION_S`` under the behaviour policy (a
#: replay with something to see on both sides). The rule, not a search for passing tests,
#: picks it: tests/mdp/test_mdp_env.py checks that this index meets it and that no lower index
#: does. The index follows the simulator's defaults: 3 before the response model was reshaped,
#: 0 until the recalibration of 2026-12-13 (3b371db), 15 since (indices 0-14 each have at most
#: one laughing speaker in 20 s; laughs are rarer with engagement baselines 0.20-0.34).
BUILTIN_DIALOG_INDEX = 15
#: Bump when the recipe below changes, so stale caches are not reused.
BUILTIN_VERSION = 1


@dataclass(frozen=True)
class BuiltinDialog:
    arrays: DialogArrays
    action_names: tuple[str, ...]
    feature_names: tuple[str, ...]

    def transitions(self):
        """Both agents' tuples of this dialog in the schema (agent 0's frames, then agent 1's),
        by the offline collector's vectorised fast path: a ready test fold for evaluators.

        Examples:
            >>> td = builtin_dialog().transitions()        # doctest: +SKIP
            >>> td.batch_size                              # doctest: +SKIP
            torch.Size([1598])
        """
        from dyad.mdp.collector import OfflineCollector

        return OfflineCollector([self.arrays], action_names=self.action_names).collect_dialog(0)


def cache_root() -> Path:
    return Path(os.environ.get("DYAD_CACHE", Path.home() / ".cache" / "dyad")) / "builtin"


@functools.lru_cache(maxsize=1)
def builtin_dialog() -> BuiltinDialog:
    """The built-in dialog (computed on first use, then read from the cache)."""
    from dyad.features import FeatureConfig, feature_names
    from dyad.mdp.dataset import plain
    from dyad.mdp.wiring import resolve_action_space
    from dyad.rewards import RewardConfig

    import dyad
    from dyad.mdp.simulated import builtin_sim_config

    feats, reward, space = FeatureConfig(), RewardConfig(), resolve_action_space(None)
    # Keyed by every config that shapes it (and the dyad version), so a changed default
    # anywhere upstream gives a new built-in dialog rather than a stale cached one.
    key = hashlib.sha256(json.dumps(
        [BUILTIN_VERSION, getattr(dyad, "__version__", ""), BUILTIN_SEED, BUILTIN_DIALOG_INDEX, BUILTIN_DURATION_S,
         plain(builtin_sim_config()), plain(feats), plain(reward), plain(space)],
        sort_keys=True, default=str).encode()).hexdigest()[:16]
    path = cache_root() / f"dialog-{key}.npz"
    names = tuple(feature_names(feats))
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = DialogArrays("builtin", "builtin", ("Ses01_F", "Ses01_M"), ("F", "M"),
                                      (z["features_0"], z["features_1"]), z["actions"], z["rewards"])
            return BuiltinDialog(arrays, tuple(space.action_names), names)
        except (OSError, KeyError, ValueError):
            pass  # unreadable cache: recompute it
    arrays = _compute(feats, reward, space)
    atomic_write(path, lambda fh: np.savez(fh, features_0=arrays.features[0], features_1=arrays.features[1],
                                          actions=arrays.actions, rewards=arrays.rewards))
    return BuiltinDialog(arrays, tuple(space.action_names), names)


def builtin_corpus_dialog(space_names: tuple[str, ...] = ("none", "laugh")):  # noqa: ANN201 - Dialog
    """The built-in simulated dialog as a corpus :class:`~dyad.corpus.model.Dialog` with audio."""
    from dyad.corpus.model import AudioChannel, Dialog, Speaker
    from dyad.mdp.simulated import FOLLOW_BEHAVIOUR, builtin_partner

    partner = builtin_partner(BUILTIN_DIALOG_INDEX, action_names=space_names)
    audio = np.empty((2, partner.n_frames, partner.cfg.samples_per_frame), dtype=np.float32)
    for t in range(partner.n_frames):
        audio[:, t] = partner.step([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR]).audio
    so_far = partner.dialog_so_far(dialog_id="builtin", session="builtin")
    speakers = tuple(
        Speaker(s.id, s.role, AudioChannel.from_array(audio[i].reshape(-1)), list(s.turns), list(s.events))
        for i, s in enumerate(so_far.speakers)
    )
    return Dialog("builtin", "builtin", speakers, so_far.duration, {"source": "dyad.mdp.builtin"})


def _compute(feats, reward, space) -> DialogArrays:  # noqa: ANN001
    from dyad.mdp.config import MdpConfig
    from dyad.mdp.wiring import dialog_arrays

    dialog = builtin_corpus_dialog(tuple(space.action_names))
    return dialog_arrays(dialog, features=feats, reward=reward, action_space=space,
                         mdp=MdpConfig(allow_agents_without_events=True), feature_cache_dir=None)
