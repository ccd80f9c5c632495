"""Random per-dialog arrays of the right shapes, for tests and benchmarks of the MDP core.

These are not a model of conversation (that is :mod:`dyad.simulate`): features are Gaussian
noise, actions are runs of backchannels, rewards a smooth positive signal. They exercise the
dataset, folds, env and collector without the upstream stages.
"""

from __future__ import annotations

import numpy as np

from dyad.mdp.tuples import DialogArrays
from dyad.timebase import DEFAULT_HOP_S


def synthetic_dialog(
    dialog: str,
    session: str,
    *,
    n_frames: int = 400,
    n_features: int = 209,
    n_actions: int = 2,
    seed: int = 0,
    speakers: tuple[str, str] | None = None,
    roles: tuple[str, str] = ("F", "M"),
    hop_s: float = DEFAULT_HOP_S,
) -> DialogArrays:
    """One random dialog (deterministic in ``seed``).

    Examples:
        >>> synthetic_dialog("d0", "s0", n_frames=10, n_features=4).n_transitions
        18
    """
    rng = np.random.default_rng(seed)
    feats = tuple(rng.standard_normal((n_frames, n_features), dtype=np.float32) for _ in range(2))
    actions = np.zeros((2, n_frames), dtype=np.int64)
    for i in range(2):
        n_runs = max(1, n_frames // 200)
        starts = rng.integers(0, n_frames, size=n_runs)
        lengths = rng.integers(5, 60, size=n_runs)
        labels = rng.integers(1, n_actions, size=n_runs) if n_actions > 1 else np.zeros(n_runs, np.int64)
        for s, L, a in zip(starts, lengths, labels):
            actions[i, s : s + L] = a
    t = np.arange(n_frames) * hop_s
    phase = rng.uniform(0, 2 * np.pi, size=(2, 1))
    rewards = (0.2 + 0.1 * np.sin(2 * np.pi * t / 15.0 + phase)).astype(np.float32)
    return DialogArrays(
        dialog=dialog,
        session=session,
        speakers=speakers or (f"{dialog}_A", f"{dialog}_B"),
        roles=roles,
        features=feats,
        actions=actions,
        rewards=rewards,
        hop_s=hop_s,
    )


def synthetic_corpus_arrays(
    n_sessions: int = 5,
    dialogs_per_session: int = 2,
    *,
    n_frames: int = 400,
    n_features: int = 209,
    n_actions: int = 2,
    seed: int = 0,
) -> list[DialogArrays]:
    """Random dialogs over sessions ``s0..``; speakers are per session (``s0_F``, ``s0_M``).

    Frame counts vary by up to 10 % between dialogs so that trajectories differ in length.
    """
    out = []
    rng = np.random.default_rng(seed)
    for s in range(n_sessions):
        for d in range(dialogs_per_session):
            T = int(n_frames * rng.uniform(0.9, 1.1))
            out.append(
                synthetic_dialog(
                    f"s{s}_d{d}", f"s{s}", n_frames=T, n_features=n_features, n_actions=n_actions,
                    seed=seed * 100003 + s * 1009 + d, speakers=(f"s{s}_F", f"s{s}_M"),
                )
            )
    return out
