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

import dataclasses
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
        header: the dialog's ids (a :class:`~dyad.mdp.dataset.DialogHeader`), reported by
            ``DyadParallelEnv.dialog_header`` so online tuples carry real ids; ``None``: unknown.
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
        header: Any = None,
    ) -> None:
        if len(extractors) != 2:
            raise ValueError("SimulatedBackend needs one streaming extractor per speaker")
        self.partner = partner
        self.extractors = list(extractors)
        self.n_frames = int(n_frames)
        self.reward_fn = reward_fn
        self.recorded_actions = recorded
        self.hop_s = float(hop_s)
        self.header = header
        self.t = 0
        self._played = np.zeros((2, 0), dtype=np.int64)

    def _advance(self, actions: Sequence[int], record: int | None = None) -> np.ndarray:
        """One partner frame; returns the (2, F) feature rows it completes."""
        out = self.partner.step([int(a) for a in actions])
        if record is not None and getattr(out, "actions", None) is not None:
            self._played[:, record] = out.actions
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
        self._played = np.zeros((2, start + 1), dtype=np.int64)
        # The extractor needs the audio history, so play the recording up to the start frame.
        for k in range(start + 1):
            feats = self._advance([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR], record=k)
        self.t = start
        assert feats is not None
        return feats

    def history_actions(self, stop: int) -> np.ndarray:
        """(2, stop) actions at frames ``0 .. stop-1`` before the episode: the recording's labels
        (what the dataset's own-action columns use), else what the partner played."""
        if self.recorded_actions is not None:
            return self.recorded_actions[:, :stop]
        return self._played[:, :stop]

    def recorded(self, t: int) -> np.ndarray:
        if self.recorded_actions is None:
            return np.full(2, FOLLOW_BEHAVIOUR, dtype=np.int64)
        return self.recorded_actions[:, t]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        feats = self._advance(actions)
        self.t += 1
        return feats, np.asarray(self.reward_fn(self.partner, self.t), dtype=np.float32)


def partner_backend_factory(
    make_partner: Callable[[int], Any],
    *,
    features: Any = None,
    reward: Any = None,
    action_space: Any = None,
) -> Callable[[int, np.random.Generator], SimulatedBackend]:
    """A ``simulator`` for ``DyadParallelEnv(mode="simulated")`` from a partner constructor.

    Args:
        make_partner: ``dialog_index -> InteractivePartner`` (its ``action_names`` must be the
            action space's).
        features: ``FeatureConfig`` of the streaming extractors (must be causal).
        reward: ``RewardConfig`` of the pace reward (window alignment must be ``"past"``).
        action_space: ``ActionSpace`` / config / name, for the recorded (behaviour) labels.
    """
    from dyad.features import FeatureConfig, StreamingExtractor
    from dyad.mdp.wiring import resolve_action_space
    from dyad.rewards import RewardConfig

    features = features if features is not None else FeatureConfig()
    reward = reward if reward is not None else RewardConfig()
    space = resolve_action_space(action_space)
    hop = float(getattr(features, "hop_s", DEFAULT_HOP_S))
    reward_fn = PaceReward(reward, hop)

    # A partner (and its recording) is built once per dialog and reused by later resets:
    # ``reset`` restores it to the recording's start, so reuse changes nothing but speed.
    backends: dict[int, SimulatedBackend] = {}

    def make(index: int, rng: np.random.Generator) -> SimulatedBackend:
        if index in backends:
            return backends[index]
        partner = make_partner(index)
        if tuple(partner.action_names) != tuple(space.action_names):
            raise MdpError(
                f"simulated dialog {index}: the partner's actions {tuple(partner.action_names)} differ from the "
                f"action space's {tuple(space.action_names)}"
            )
        backends[index] = SimulatedBackend(
            partner,
            [StreamingExtractor(features), StreamingExtractor(features)],
            n_frames=partner.n_frames,
            reward_fn=reward_fn,
            recorded=np.asarray(partner.recorded_actions(space), dtype=np.int64),
            hop_s=hop,
            header=partner_header(partner),
        )
        return backends[index]

    return make


def partner_header(partner: Any) -> Any:
    """The ids of a partner's dialog as a :class:`~dyad.mdp.dataset.DialogHeader`.

    A partner made from a simulated corpus' dialog (``InteractivePartner.from_dialog``) has
    that dialog's ids; a built-in partner gets the names its ``dialog_so_far`` gives the dialog
    (``sim<k>``, ``Session<s+1>``, speakers ``Ses<ss>_F`` / ``Ses<ss>_M``). ``None`` when the
    partner carries neither.
    """
    from dyad.mdp.dataset import DialogHeader

    dialog = getattr(partner, "dialog", None)
    n = int(getattr(partner, "n_frames", 0))
    if dialog is not None and getattr(dialog, "speakers", None):
        return DialogHeader(dialog.id, dialog.session, (dialog.speakers[0].id, dialog.speakers[1].id),
                            (dialog.speakers[0].role, dialog.speakers[1].role), n)
    if not hasattr(partner, "session_index") or not hasattr(partner, "dialog_index"):
        return None
    s = int(partner.session_index)
    roles = ("F", "M")  # InteractivePartner: speaker 0 is female, 1 is male, as in IEMOCAP
    return DialogHeader(getattr(partner, "dialog_id", "") or f"sim{int(partner.dialog_index)}", f"Session{s + 1}",
                        tuple(f"Ses{s + 1:02d}_{r}" for r in roles), roles, n)  # type: ignore[arg-type]


def simulated_backend_factory(dialogs: Sequence[Any], *, partner_cfg: Any = None, **kwargs: Any) -> Callable[[int, np.random.Generator], SimulatedBackend]:
    """``partner_backend_factory`` over the dialogs of a simulated corpus (``read_corpus("simulated")``)."""
    from dyad.mdp.wiring import resolve_action_space
    from dyad.simulate.partner import InteractivePartner

    names = tuple(resolve_action_space(kwargs.get("action_space")).action_names)
    return partner_backend_factory(
        lambda i: InteractivePartner.from_dialog(dialogs[i], partner_cfg, action_names=names), **kwargs
    )


class PaceReward:
    """Rewards of both agents at a frame: the partners' pace from what is observable so far.

    The dialog so far is what an online observer knows at ``now`` (the end of the frame
    just simulated), as ``dyad.rewards.observed_until`` defines it: the partner's completed
    events; turns and looks (``gaze_event_type``, ``directed_gaze_event_type``: states whose
    connection events count at their onset) that have started, the ongoing ones closed at
    ``now``; ongoing backchannels are left out (they count when they end). So the online
    reward of a rollout equals ``agent_rewards`` of the finished rollout (with the two-sided
    gaze rule) on every frame but one kind: at frame ``t`` it lacks the connection events
    completed exactly at ``t``'s end stamp, which only the next frame reveals (offline they
    count from ``t``, online from ``t + 1``; docs/schema.md, tested exactly).
    Only a causal (``"past"``) pace window can be computed online.
    """

    def __init__(self, cfg: Any, hop_s: float) -> None:
        if getattr(cfg, "alignment", "past") != "past":
            raise MdpError(
                f"simulated rewards need a causal pace window (reward.alignment='past'), got {cfg.alignment!r}"
            )
        # The simulator observes both speakers' gaze, and a dialog so far must not decide the
        # gaze rule from later events: "auto" becomes "two" (what "auto" gives offline on
        # every simulated dialog in which both speakers look at each other at least once).
        if getattr(cfg, "gaze_sides", "two") == "auto":
            cfg = dataclasses.replace(cfg, gaze_sides="two")
        self.cfg = cfg
        self.hop_s = hop_s
        self.states = {getattr(cfg, "gaze_event_type", "gaze_at_partner"),
                       getattr(cfg, "directed_gaze_event_type", "directed_gaze")}

    def dialog_so_far(self, partner: Any) -> Any:
        """The partner's dialog as observable at the end of its last simulated frame."""
        from dataclasses import replace

        from dyad.rewards import observed_until

        closed = partner.dialog_so_far()
        with_open = partner.dialog_so_far(include_open=True)
        opened = partner.open_events()
        speakers = []
        for i, (c, o) in enumerate(zip(closed.speakers, with_open.speakers)):
            looks = [e for e in opened[i] if e.type in self.states]  # ongoing looks count at onset
            events = sorted([*c.events, *looks], key=lambda e: (e.start, e.end, e.type))
            speakers.append(replace(c, turns=list(o.turns), events=events))
        return observed_until(replace(closed, speakers=tuple(speakers)), closed.duration, self.cfg)

    def __call__(self, partner: Any, frame: int) -> np.ndarray:
        from dyad.rewards import agent_rewards

        r = np.asarray(agent_rewards(self.dialog_so_far(partner), self.cfg, hop_s=self.hop_s), dtype=np.float32)
        if r.shape[1] != frame + 1:
            raise MdpError(f"simulated rewards: expected {frame + 1} frames so far, the partner has {r.shape[1]}")
        return r[:, frame]


def builtin_sim_config() -> Any:
    """The simulator's default config, shrunk to built-in-size dialogs."""
    from dyad.mdp.builtin import BUILTIN_DURATION_S, BUILTIN_SEED
    from dyad.simulate.config import SimConfig

    return SimConfig(seed=BUILTIN_SEED, sessions=1, dialogs_per_session=1, minutes=BUILTIN_DURATION_S / 60.0)


def builtin_partner(dialog_index: int = 0, *, action_names: Sequence[str] = ("none", "laugh"), audio: bool = True) -> Any:
    """A fresh simulated dyad of the built-in size (no corpus on disk needed)."""
    from dyad.mdp.builtin import BUILTIN_DURATION_S, BUILTIN_SEED
    from dyad.simulate.partner import InteractivePartner

    return InteractivePartner(builtin_sim_config(), seed=BUILTIN_SEED, dialog_index=dialog_index,
                              duration_s=BUILTIN_DURATION_S, action_names=tuple(action_names), audio=audio)


def default_simulator(mdp: MdpConfig, n_dialogs: int = 4, *, action_space: Any = None) -> tuple[Callable[[int, np.random.Generator], SimulatedBackend], int, tuple[str, ...], tuple[str, ...]]:
    """Simulator over built-in-size simulated dyads: ``(factory, n_dialogs, action_names, feature_names)``.

    Args:
        mdp: MDP config.
        n_dialogs: how many simulated dialogs the env draws from (``reset(seed)`` picks one).
        action_space: the agents' action space (an ``ActionSpace``, config, registered name or
            sequence of action names); the partners are built with its names, so each index
            means the same backchannel to the simulator as to the agents. Default: the
            default action space.
    """
    from dyad.features import FeatureConfig, feature_names
    from dyad.mdp.wiring import resolve_action_space

    space = resolve_action_space(action_space)
    feats = FeatureConfig()
    names = tuple(space.action_names)
    factory = partner_backend_factory(lambda i: builtin_partner(i, action_names=names), features=feats, action_space=space)
    return factory, n_dialogs, names, tuple(feature_names(feats))
