"""Simulated mode of ``dyad/Backchannel-v0``: the simulator's interactive partner in the loop.

Each env step passes both agents' actions to ``InteractivePartner.step``, which produces the
next 25 ms of audio of both speakers; a ``StreamingExtractor`` per speaker turns it into the
next feature row, and the rewards are the partners' pace computed from the events so far. So,
unlike replay, what an agent does changes what its partner says and does next.

Timing: the observation at frame ``t`` uses audio up to the end of frame ``t``; the actions
chosen on it are executed by the partner during frame ``t + 1`` (a decision at the stamp
``(t + 1) * hop`` takes effect from the next frame, as it would on a robot).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from dyad.mdp.config import MdpConfig
from dyad.mdp.tuples import MdpError
from dyad.timebase import DEFAULT_HOP_S

#: ``InteractivePartner.step`` code for "follow the recorded / behaviour policy".
FOLLOW_BEHAVIOUR = -1


class SimulatedBackend:
    """Drives an interactive partner frame by frame for :class:`~dyad.mdp.env.DyadParallelEnv`.

    Args:
        partner: an object with the ``InteractivePartner`` step API (``restore``, ``step``,
            ``history_events``).
        extractors: two streaming extractors (``push(samples) -> (k, F)``, ``reset()``).
        n_frames: frames in the episode.
        reward_fn: ``(partner, frame) -> (2,) float`` the agents' rewards at ``frame``.
        recorded: (2, T) behaviour-policy labels (reported in ``infos``), or ``None``.
        hop_s: frame hop.
    """

    def __init__(
        self,
        partner: Any,
        extractors: Sequence[Any],
        *,
        n_frames: int,
        reward_fn: Callable[[Any, int], np.ndarray],
        recorded: np.ndarray | None = None,
        hop_s: float = DEFAULT_HOP_S,
    ) -> None:
        if len(extractors) != 2:
            raise ValueError("SimulatedBackend needs one streaming extractor per speaker")
        self.partner = partner
        self.extractors = list(extractors)
        self.n_frames = int(n_frames)
        self.reward_fn = reward_fn
        self.recorded_actions = recorded
        self.hop_s = float(hop_s)
        self.t = 0

    def _advance(self, actions: Sequence[int]) -> np.ndarray:
        """One partner frame; returns the (2, F) feature rows it completes."""
        out = self.partner.step([int(a) for a in actions])
        audio = np.asarray(out.audio, dtype=np.float32)
        rows = []
        for i in (0, 1):
            r = self.extractors[i].push(audio[i])
            if r.shape[0] != 1:
                raise MdpError(
                    f"simulated frame {getattr(out, 'frame', '?')}: speaker {i}'s extractor produced {r.shape[0]} rows "
                    f"from {audio.shape[-1]} samples, expected exactly 1 (hop mismatch between simulator and features?)"
                )
            rows.append(r[0])
        return np.stack(rows)

    def reset(self, start: int) -> np.ndarray:
        self.partner.restore(0)
        for ex in self.extractors:
            ex.reset()
        feats = None
        # The extractor needs the audio history, so play the recording up to the start frame.
        for _ in range(start + 1):
            feats = self._advance([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR])
        self.t = start
        assert feats is not None
        return feats

    def recorded(self, t: int) -> np.ndarray:
        if self.recorded_actions is None:
            return np.full(2, FOLLOW_BEHAVIOUR, dtype=np.int64)
        return self.recorded_actions[:, t]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        feats = self._advance(actions)
        self.t += 1
        return feats, np.asarray(self.reward_fn(self.partner, self.t), dtype=np.float32)


def simulated_backend_factory(
    dialogs: Sequence[Any],
    *,
    features: Any = None,
    reward: Any = None,
    action_space: Any = None,
    partner_cfg: Any = None,
) -> Callable[[int, np.random.Generator], SimulatedBackend]:
    """A ``simulator`` argument for ``DyadParallelEnv(mode="simulated")`` over simulated dialogs.

    Args:
        dialogs: dialogs of a simulated corpus (``read_corpus("simulated", ...)``).
        features: ``FeatureConfig`` of the streaming extractor (must be causal).
        reward: ``RewardConfig`` of the pace reward.
        action_space: ``ActionSpace`` / config / name.
        partner_cfg: passed to ``InteractivePartner.from_dialog``.
    """
    from dyad.features import FeatureConfig, StreamingExtractor
    from dyad.mdp.wiring import resolve_action_space
    from dyad.rewards import RewardConfig
    from dyad.simulate import InteractivePartner

    features = features if features is not None else FeatureConfig()
    reward = reward if reward is not None else RewardConfig()
    space = resolve_action_space(action_space)
    hop = float(getattr(features, "hop_s", DEFAULT_HOP_S))

    def make(index: int, rng: np.random.Generator) -> SimulatedBackend:
        dialog = dialogs[index]
        partner = InteractivePartner.from_dialog(dialog, partner_cfg)
        recorded = np.asarray(partner.recorded_actions(space), dtype=np.int64)
        from dyad.timebase import n_frames

        return SimulatedBackend(
            partner,
            [StreamingExtractor(features), StreamingExtractor(features)],
            n_frames=n_frames(dialog.duration, hop),
            reward_fn=PaceReward(dialog, reward, hop),
            recorded=recorded,
            hop_s=hop,
        )

    return make


class PaceReward:
    """Rewards of both agents at a frame from the partner's events so far (pace of CEs).

    The reward stage's ``agent_rewards`` runs on a copy of the dialog whose events and turns
    are those the interactive partner has produced up to now, so the reward reacts to what
    the agents did; with a causal (``"past"``) pace window it only needs the past.
    """

    def __init__(self, dialog: Any, cfg: Any, hop_s: float) -> None:
        self.dialog = dialog
        self.cfg = cfg
        self.hop_s = hop_s
        if getattr(cfg, "alignment", "past") != "past":
            raise MdpError(
                f"dialog {dialog.id!r}: simulated rewards need a causal pace window (reward.alignment='past'), "
                f"got {cfg.alignment!r}"
            )

    def __call__(self, partner: Any, frame: int) -> np.ndarray:
        from dataclasses import replace

        from dyad.rewards import agent_rewards

        history = partner.history_events()
        now = (frame + 1) * self.hop_s
        speakers = tuple(
            replace(s, events=list(history[i]), turns=[t for t in s.turns if t.start < now])
            for i, s in enumerate(self.dialog.speakers)
        )
        partial = replace(self.dialog, speakers=speakers, duration=max(now, self.hop_s))
        r = np.asarray(agent_rewards(partial, self.cfg, hop_s=self.hop_s), dtype=np.float32)
        return r[:, min(frame, r.shape[1] - 1)]


def builtin_corpus(root: Path) -> Any:
    """A one-dialog simulated corpus under ``root`` (written once, then read)."""
    from dyad.corpus.registry import read_corpus
    from dyad.simulate import SimConfig, simulate_corpus

    out = Path(root) / "corpus"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        simulate_corpus(_builtin_sim_config(SimConfig), out, progress=False)
    return read_corpus("simulated", root=out)


def _builtin_sim_config(cls: Any) -> Any:
    """The simulator's default config shrunk to one short dialog."""
    from dataclasses import fields, replace

    from dyad.mdp.builtin import BUILTIN_DURATION_S, BUILTIN_SEED

    cfg = cls()
    wanted = {"n_sessions": 1, "sessions": 1, "dialogs_per_session": 1, "seed": BUILTIN_SEED,
              "dialog_minutes": BUILTIN_DURATION_S / 60.0, "duration_s": BUILTIN_DURATION_S}
    names = {f.name for f in fields(cfg)}
    return replace(cfg, **{k: v for k, v in wanted.items() if k in names})


def default_simulator(mdp: MdpConfig) -> tuple[Callable[[int, np.random.Generator], SimulatedBackend], int, tuple[str, ...], tuple[str, ...]]:
    """Simulator over the built-in simulated dialog: ``(factory, n_dialogs, action_names, feature_names)``."""
    from dyad.features import FeatureConfig, feature_names
    from dyad.mdp.builtin import cache_root
    from dyad.mdp.wiring import resolve_action_space

    corpus = builtin_corpus(cache_root())
    space = resolve_action_space(None)
    feats = FeatureConfig()
    factory = simulated_backend_factory(corpus.dialogs, features=feats, action_space=space)
    return factory, len(corpus.dialogs), tuple(space.action_names), tuple(feature_names(feats))
