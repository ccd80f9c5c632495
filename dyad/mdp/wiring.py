"""From a corpus and the stage configs to per-dialog arrays, through the upstream stages.

The thin layer between :mod:`dyad.corpus` + :mod:`dyad.features` + :mod:`dyad.rewards` +
:mod:`dyad.actions` and the array core of the MDP (:mod:`dyad.mdp.tuples`):

- features: ``dyad.features.cached_features(dialog, i, cfg, cache_dir)`` per speaker (own
  channel; agent ``i`` later observes row ``1 - i``);
- rewards: ``dyad.rewards.agent_rewards(dialog, cfg, hop_s)`` (row i = partner's pace);
- actions: ``get_action_space(cfg).labels(dialog, i, hop_s)``.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from dyad.corpus.model import Corpus, Dialog
from dyad.mdp.config import MdpConfig
from dyad.mdp.dataset import DialogHeader, DyadDataset, build_dataset_from_arrays, plain
from dyad.mdp.tuples import DialogArrays, MdpError
from dyad.timebase import DEFAULT_HOP_S, n_frames

log = logging.getLogger(__name__)


def resolve_action_space(action_space: Any) -> Any:
    """An ``ActionSpace`` from itself, an ``ActionSpaceConfig``, a name, a sequence of action
    names (``("none", "laugh", "nod", "smile")``), or ``None`` (default).

    A sequence of names selects the registered space with exactly those names, else a
    ``multi``-style space over them (each action labelled from the event type of its name).

    Examples:
        >>> resolve_action_space(("none", "laugh", "nod", "smile")).name
        'multi'
        >>> resolve_action_space(("none", "smile", "laugh")).action_names
        ('none', 'smile', 'laugh')
    """
    if hasattr(action_space, "labels") and hasattr(action_space, "action_names"):
        return action_space
    from dyad.actions import ActionSpaceConfig, get_action_space, registered_action_spaces

    if action_space is None:
        return get_action_space(ActionSpaceConfig())
    if isinstance(action_space, str):
        return get_action_space(ActionSpaceConfig(name=action_space))
    if isinstance(action_space, (list, tuple)) and all(isinstance(n, str) for n in action_space):
        names = tuple(action_space)
        if not names or names[0] != "none":
            raise ValueError(f"action names must start with 'none', got {names}")
        for registered in registered_action_spaces():
            space = get_action_space(registered)
            if tuple(space.action_names) == names:
                return space
        return get_action_space(ActionSpaceConfig(name="multi", actions=list(names[1:])))
    return get_action_space(action_space)


def action_space_config(space: Any) -> Any:
    """What to hash for an action space: all its fields (names, precedence, event types, detector)."""
    import dataclasses

    if dataclasses.is_dataclass(space):
        return plain(space)
    return {"name": getattr(space, "name", None), "actions": list(space.action_names)}


def hop_of(features: Any) -> float:
    return float(getattr(features, "hop_s", DEFAULT_HOP_S))


def dialog_header(dialog: Dialog, hop_s: float) -> DialogHeader:
    return DialogHeader(
        dialog=dialog.id,
        session=dialog.session,
        speakers=(dialog.speakers[0].id, dialog.speakers[1].id),
        roles=(dialog.speakers[0].role, dialog.speakers[1].role),
        n_frames=n_frames(dialog.duration, hop_s),
    )


def check_dialog(dialog: Dialog, hop_s: float, mdp: MdpConfig) -> None:
    """Reject a dialog the MDP cannot use, with an error naming it."""
    where = f"dialog {dialog.id!r} (session {dialog.session!r})"
    T = n_frames(dialog.duration, hop_s)
    if T == 0:
        raise MdpError(f"{where}: no frames (duration {dialog.duration:.4f} s is shorter than one {hop_s} s hop)")
    if T < 2:
        raise MdpError(f"{where}: needs at least 2 frames for one transition, has {T}")
    if not mdp.allow_agents_without_events:
        for i, spk in enumerate(dialog.speakers):
            if not spk.events and not spk.turns:
                raise MdpError(
                    f"{where}: agent {i} (speaker {spk.id!r}) has no events (and no turns): its annotations are "
                    "probably missing; set mdp.allow_agents_without_events=true to accept it"
                )


def agents_without_events(corpus: Corpus) -> list[str]:
    """``"dialog:speaker"`` of every speaker with turns but no events (it never backchannels:
    legitimate, e.g. an IEMOCAP speaker who never laughs, but worth reporting)."""
    return [f"{d.id}:{s.id}" for d in corpus.dialogs for s in d.speakers if not s.events]


def agents_without_actions(corpus: Corpus, space: Any, hop_s: float) -> list[str]:
    """``"dialog:speaker"`` of every speaker that has events but none of them labels an action
    of ``space`` (e.g. only nods in the ``laugh`` space): all its actions are "none", like a
    speaker without events, which is worth reporting rather than accepting silently.

    Computed from the action labels themselves (``space.labels``: interval masks, no audio),
    so it agrees with the dataset whatever the space's event mapping is.
    """
    out = []
    for d in corpus.dialogs:
        for i, s in enumerate(d.speakers):
            if s.events and not np.any(np.asarray(space.labels(d, i, hop_s=hop_s))):
                out.append(f"{d.id}:{s.id}")
    return out


def dialog_arrays(
    dialog: Dialog,
    *,
    features: Any = None,
    reward: Any = None,
    action_space: Any = None,
    mdp: MdpConfig | None = None,
    feature_cache_dir: str | Path | None = None,
) -> DialogArrays:
    """Per-dialog arrays via the upstream stages, checked for consistent lengths.

    Args:
        dialog: the dialog.
        features: ``FeatureConfig`` (default config when ``None``).
        reward: ``RewardConfig``.
        action_space: ``ActionSpace``, ``ActionSpaceConfig`` or name.
        mdp: MDP config.
        feature_cache_dir: feature cache root (``None``: compute without caching).

    Raises:
        MdpError: naming the dialog on no frames, an agent without any annotation (no events,
            no turns), or mismatched feature / reward / action lengths.
    """
    from dyad.features import FeatureConfig, cached_features
    from dyad.rewards import RewardConfig, agent_rewards

    features = features if features is not None else FeatureConfig()
    reward = reward if reward is not None else RewardConfig()
    space = resolve_action_space(action_space)
    mdp = mdp or MdpConfig()
    hop = hop_of(features)
    check_dialog(dialog, hop, mdp)
    where = f"dialog {dialog.id!r} (session {dialog.session!r})"
    T = n_frames(dialog.duration, hop)
    feats = tuple(cached_features(dialog, i, features, feature_cache_dir) for i in (0, 1))
    rewards = np.asarray(agent_rewards(dialog, reward, hop_s=hop), dtype=np.float32)
    actions = np.stack([np.asarray(space.labels(dialog, i, hop_s=hop), dtype=np.int64) for i in (0, 1)])
    lengths = {
        "features[0]": feats[0].shape[0], "features[1]": feats[1].shape[0],
        "rewards": rewards.shape[-1], "actions": actions.shape[-1],
    }
    if any(v != T for v in lengths.values()) or rewards.shape != (2, T):
        raise MdpError(f"{where}: per-frame lengths disagree (expected {T} frames of {hop} s): {lengths}")
    return DialogArrays(
        dialog=dialog.id,
        session=dialog.session,
        speakers=(dialog.speakers[0].id, dialog.speakers[1].id),
        roles=(dialog.speakers[0].role, dialog.speakers[1].role),
        features=feats,
        actions=actions,
        rewards=rewards,
        hop_s=hop,
        metadata={k: v for k, v in dialog.metadata.items() if isinstance(v, (str, int, float, bool))},
    )


def corpus_fingerprint(corpus: Corpus) -> dict[str, Any]:
    """What identifies a corpus' content for the dataset hash (cheap: stats, no audio reads)."""
    dialogs = []
    for d in sorted(corpus.dialogs, key=lambda d: d.id):
        spk = []
        for s in d.speakers:
            h = hashlib.sha256()
            for e in s.events:
                h.update(f"{e.type}|{e.start:.6f}|{e.end:.6f}|{e.source};".encode())
            for t in s.turns:
                h.update(f"T|{t.start:.6f}|{t.end:.6f};".encode())
            audio = None
            if s.audio is not None and s.audio.source is not None:
                try:
                    st = os.stat(s.audio.source)
                    audio = [str(s.audio.source), st.st_size, st.st_mtime_ns, s.audio.channel]
                except OSError:
                    audio = [str(s.audio.source), None, None, s.audio.channel]
            spk.append({"id": s.id, "role": s.role, "n_events": len(s.events), "annotations": h.hexdigest()[:16],
                        "audio": audio, "head": s.head is not None})
        dialogs.append({"id": d.id, "session": d.session, "duration": round(float(d.duration), 6), "speakers": spk})
    return {"name": corpus.name, "dialogs": dialogs}


def build_dataset(
    corpus: Corpus,
    *,
    features: Any = None,
    reward: Any = None,
    action_space: Any = None,
    mdp: MdpConfig | None = None,
    cache_dir: str | Path | None = None,
    feature_cache_dir: str | Path | None = None,
    force: bool = False,
) -> DyadDataset:
    """Build (or reuse) the tuple dataset of a corpus, both agents of every dyad.

    Args:
        corpus: the corpus.
        features: ``FeatureConfig``.
        reward: ``RewardConfig``.
        action_space: ``ActionSpace``, ``ActionSpaceConfig`` or name.
        mdp: MDP config.
        cache_dir: dataset root (default ``mdp.cache_dir``).
        feature_cache_dir: feature cache root (default ``<cache_dir>/features``).
        force: rebuild even when a matching dataset exists.

    Examples:
        >>> ds = build_dataset(read_corpus("simulated", root="sim/"), cache_dir="cache/mdp")  # doctest: +SKIP
        >>> ds.meta["counts"]["tuples"], ds.action_names                                    # doctest: +SKIP
    """
    from dyad.features import FeatureConfig, feature_names
    from dyad.rewards import RewardConfig

    mdp = mdp or MdpConfig()
    features = features if features is not None else FeatureConfig()
    reward = reward if reward is not None else RewardConfig()
    space = resolve_action_space(action_space)
    root = Path(cache_dir if cache_dir is not None else mdp.cache_dir)
    fcache = Path(feature_cache_dir) if feature_cache_dir is not None else root / "features"
    hop = hop_of(features)
    if not corpus.dialogs:
        raise MdpError(f"corpus {corpus.name!r} has no dialogs")
    for d in corpus.dialogs:
        check_dialog(d, hop, mdp)
    dialogs = list(corpus.dialogs)
    headers = [dialog_header(d, hop) for d in dialogs]

    def load(i: int) -> DialogArrays:
        return dialog_arrays(dialogs[i], features=features, reward=reward, action_space=space, mdp=mdp,
                             feature_cache_dir=fcache)

    config = {
        "features": plain(features),
        "reward": plain(reward),
        "action_space": action_space_config(space),
        "corpus": corpus_fingerprint(corpus),
    }
    silent = agents_without_events(corpus)
    if silent:
        log.warning("%d of %d agents have no events (all their actions are 'none'): %s", len(silent),
                    2 * len(corpus.dialogs), ", ".join(silent[:10]) + (" ..." if len(silent) > 10 else ""))
    outside = agents_without_actions(corpus, space, hop)
    if outside:
        log.warning("%d of %d agents have events but none in the action space %s (all their actions are "
                    "'none'): %s", len(outside), 2 * len(corpus.dialogs), tuple(space.action_names),
                    ", ".join(outside[:10]) + (" ..." if len(outside) > 10 else ""))
    provenance = {"corpus": corpus.name, **plain(dict(corpus.provenance)),
                  "skipped": [str(s) for s in corpus.skipped], "agents_without_events": silent,
                  "agents_without_actions": outside}
    if getattr(space, "while_speaking", "keep") == "drop":
        # a counted skip: the events that got no label because they start in the agent's own turn
        from dyad.actions import while_speaking_counts

        counts = while_speaking_counts(corpus.dialogs, space)
        provenance["dropped_while_speaking"] = {a: c["while_speaking"] for a, c in counts.items()}
        log.info("action_space.while_speaking=drop: no label for %s (events starting in the agent's own turn)",
                 ", ".join(f"{c['while_speaking']} of {c['events']} {a}" for a, c in counts.items()))
    return build_dataset_from_arrays(
        headers=headers, load=load, feature_names=feature_names(features), action_names=space.action_names,
        mdp=mdp, cache_dir=root, config=config, provenance=provenance, force=force,
    )
