"""``dyad/Backchannel-v0``: a dyad as a two-agent PettingZoo parallel env.

Both speakers are environment and agent at once (the paper's role swap, generalised): agent
``speaker_i`` observes its partner's speech features, acts with a backchannel of the action
space, and is rewarded with its partner's engagement (pace of connection events).

Two modes:

- **replay** (default): steps through recorded dialogs. Recorded partners do *not* react to
  the agents' actions: the next observation and reward are the recording's whatever the
  agent does, so the env is a faithful player of the logged data (and of the dataset's
  tuples), not a model of the partner. ``infos[agent]["recorded_action"]`` carries the
  action the recorded speaker took at the current frame (the behaviour policy); it is ``-1``
  on the final, truncated step, after which no decision is taken.
- **simulated**: the partner is the simulated dyad's :class:`InteractivePartner`; each step
  feeds both agents' actions to it, turns the next 25 ms of audio into features with the
  streaming extractor, and computes rewards from the events so far, so actions change what
  happens next.

``DyadParallelEnv()`` with no arguments replays a small built-in simulated dialog.

Frame alignment matches :mod:`dyad.mdp.tuples`: ``reset`` gives the observation at frame
``t0``; ``step`` with the actions at frame ``t`` returns the observation and reward at
``t + 1``; the step reaching the last frame is truncated (a recording's end is not a
terminal state: ``terminated`` is always False).

Examples:
    >>> env = DyadParallelEnv()                                                # doctest: +SKIP
    >>> obs, infos = env.reset(seed=0)                                          # doctest: +SKIP
    >>> actions = {a: infos[a]["recorded_action"] for a in env.agents}         # doctest: +SKIP
    >>> obs, rewards, terminated, truncated, infos = env.step(actions)         # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from dyad.mdp import schema
from dyad.mdp.config import MdpConfig
from dyad.mdp.tuples import DialogArrays, MdpError

ENV_ID = "dyad/Backchannel-v0"
AGENT_PREFIX = schema.ENV_AGENT_PREFIX
#: Recorded action reported on the final (truncated) step: no decision follows it.
NO_ACTION = -1


class _ReplayBackend:
    """Plays one :class:`DialogArrays`; actions do not influence anything."""

    def __init__(self, arrays: DialogArrays) -> None:
        self.arrays = arrays
        self.n_frames = arrays.n_frames
        self.hop_s = arrays.hop_s
        self.t = 0

    def reset(self, start: int) -> np.ndarray:
        self.t = start
        return self.features(start)

    def features(self, t: int) -> np.ndarray:
        """(2, F): row i = speaker i's own features at frame t."""
        return np.stack([self.arrays.features[0][t], self.arrays.features[1][t]]).astype(np.float32, copy=False)

    def recorded(self, t: int) -> np.ndarray:
        return self.arrays.actions[:, t]

    def history_actions(self, stop: int) -> np.ndarray:
        """(2, stop) the actions taken at frames ``0 .. stop-1`` before the episode started."""
        return self.arrays.actions[:, :stop]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.t += 1
        return self.features(self.t), self.arrays.rewards[:, self.t].astype(np.float32)


class DyadParallelEnv(ParallelEnv):
    """Two-agent backchannel env over recorded (replay) or simulated (interactive) dyads.

    Args:
        dialogs: the dialogs to replay (one is drawn per ``reset``), or ``None`` for the
            built-in simulated dialog.
        mode: ``"replay"`` or ``"simulated"`` (default from ``mdp.env_mode``).
        action_names: names of the actions (index 0 = "none"); their count sizes the
            action space. Default: the default action space of ``dyad.actions``.
        feature_names: names of the partner feature columns (for users; optional). With the
            own-action state on, ``observation_names`` adds its columns' names.
        mdp: MDP config (own-action state, episode cap).
        simulator: for ``mode="simulated"``, a callable ``(dialog_index, rng) -> backend``
            (see :func:`dyad.mdp.simulated.simulated_backend_factory`).
        n_dialogs: number of dialogs the simulator offers (simulated mode).
        max_cycles: cap on steps per episode (PettingZoo's name; overrides
            ``mdp.env_max_steps``).

    Observation of each agent: the partner's features at the current frame (float32, F), with
    the own-action state appended when ``mdp.own_action_state`` is on.
    """

    metadata = {"name": "dyad_backchannel_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        dialogs: Sequence[DialogArrays] | None = None,
        *,
        mode: str | None = None,
        action_names: Sequence[str] | None = None,
        feature_names: Sequence[str] | None = None,
        mdp: MdpConfig | None = None,
        simulator: Callable[[int, np.random.Generator], Any] | None = None,
        n_dialogs: int | None = None,
        max_cycles: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.mdp = mdp or MdpConfig()
        self.mode = mode or self.mdp.env_mode
        if self.mode not in ("replay", "simulated"):
            raise ValueError(f"mode must be 'replay' or 'simulated', got {self.mode!r}")
        if render_mode is not None:
            raise ValueError("DyadParallelEnv has no render modes")
        self.render_mode = None
        if self.mode == "replay":
            if dialogs is None:
                from dyad.mdp.builtin import builtin_dialog

                builtin = builtin_dialog()
                dialogs = [builtin.arrays]
                action_names = action_names or builtin.action_names
                feature_names = feature_names or builtin.feature_names
            self.dialogs = list(dialogs)
            if not self.dialogs:
                raise MdpError("DyadParallelEnv needs at least one dialog to replay")
            n_features = self.dialogs[0].n_features
            for d in self.dialogs:
                if d.n_features != n_features:
                    raise MdpError(f"dialog {d.dialog!r}: {d.n_features} features, the first dialog has {n_features}")
            self.n_dialogs = len(self.dialogs)
        else:
            if simulator is None:
                from dyad.mdp.simulated import default_simulator

                # the caller's action space (if any) is the simulated partners' too
                simulator, n_dialogs, action_names, feature_names = default_simulator(
                    self.mdp, action_space=tuple(action_names) if action_names is not None else None)
            self.dialogs = []
            self.n_dialogs = int(n_dialogs or 1)
            n_features = len(feature_names) if feature_names is not None else None
        self._simulator = simulator
        if action_names is None:
            from dyad.mdp.wiring import resolve_action_space

            action_names = resolve_action_space(None).action_names  # the default action space
        self.action_names = tuple(action_names)
        self.n_actions = len(self.action_names)
        if self.mode == "replay":
            top = max(int(d.actions.max()) for d in self.dialogs)
            if top >= self.n_actions:
                raise MdpError(f"recorded action {top} outside the {self.n_actions}-action space {self.action_names}")
        if n_features is None:
            raise ValueError("simulated mode needs feature_names")
        self.n_features = int(n_features)
        self.feature_names = tuple(feature_names) if feature_names is not None else None
        if self.feature_names is not None and len(self.feature_names) != self.n_features:
            raise MdpError(f"{len(self.feature_names)} feature names for {self.n_features} feature columns")
        self.max_steps = max_cycles if max_cycles is not None else self.mdp.env_max_steps
        self.possible_agents = [f"{AGENT_PREFIX}_{i}" for i in range(2)]
        self.agents: list[str] = []
        self.own_dim = self.n_actions + 1 if self.mdp.own_action_state else 0
        self._obs_space = spaces.Box(-np.inf, np.inf, shape=(self.n_features + self.own_dim,), dtype=np.float32)
        self._act_space = spaces.Discrete(self.n_actions)
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(2 * self.n_features,), dtype=np.float32)
        self._rng = np.random.default_rng()
        self._backend: Any = None
        self._sim_headers: dict[int, Any] = {}  # simulated mode: ids of the dialogs met so far
        self._feats: np.ndarray | None = None
        self.dialog_index = -1
        self.start_frame = 0
        self.steps = 0

    @property
    def observation_names(self) -> tuple[str, ...] | None:
        """Names of the observation columns: ``feature_names`` then the own-action columns."""
        if self.feature_names is None:
            return None
        from dyad.mdp.tuples import own_action_names

        return self.feature_names + (tuple(own_action_names(self.action_names)) if self.own_dim else ())

    @classmethod
    def from_dataset(cls, ds: Any, *, dialogs: Sequence[str] | None = None, sessions: Sequence[str] | None = None,
                     **kwargs: Any) -> "DyadParallelEnv":
        """Replay dialogs of a stored :class:`~dyad.mdp.dataset.DyadDataset` (all, or some
        dialogs / sessions, e.g. a fold's test session)."""
        names = list(dialogs) if dialogs is not None else [
            d for d in ds.tables["dialog"] if sessions is None
            or next(e["session"] for e in ds.meta["episodes"] if e["dialog"] == d) in set(sessions)
        ]
        if not names:
            raise MdpError(f"dataset {ds.path}: no dialogs match dialogs={dialogs} sessions={sessions}")
        kwargs.setdefault("action_names", ds.action_names)
        kwargs.setdefault("feature_names", ds.partner_feature_names)
        if bool(ds.meta.get("own_action_state")) and "mdp" not in kwargs:
            # the dataset's own-action settings, so the env's observations equal its rows
            stored = ds.meta.get("config", {}).get("mdp", {})
            kwargs["mdp"] = MdpConfig(own_action_state=True,
                                      own_action_max_run_s=float(stored.get("own_action_max_run_s", 10.0)))
        return cls([ds.dialog_arrays(d) for d in names], mode="replay", **kwargs)

    # -- ids ----------------------------------------------------------------------------------
    def dialog_header(self, index: int) -> Any:
        """The :class:`~dyad.mdp.dataset.DialogHeader` (dialog, session, speaker and role ids,
        frame count) of dialog ``index``, or ``None`` when the env does not know it.

        Replay mode knows every dialog's (from its :class:`DialogArrays`). Simulated mode knows
        a dialog's once its partner has been built (on the first ``reset`` onto it), from the
        partner's corpus dialog or the simulator's naming (:func:`dyad.mdp.simulated.partner_header`).
        """
        from dyad.mdp.dataset import DialogHeader

        if self.mode == "replay":
            d = self.dialogs[index]
            return DialogHeader(d.dialog, d.session, d.speakers, d.roles, d.n_frames)
        return self._sim_headers.get(int(index))

    def dialog_headers(self) -> list[Any]:
        """:meth:`dialog_header` of every dialog index (``None`` where unknown)."""
        return [self.dialog_header(i) for i in range(self.n_dialogs)]

    @property
    def hop_s(self) -> float:
        """The frame hop of the dialogs (of the current backend in simulated mode)."""
        if self.mode == "replay":
            return float(self.dialogs[0].hop_s)
        if self._backend is not None:
            return float(self._backend.hop_s)
        from dyad.timebase import DEFAULT_HOP_S

        return DEFAULT_HOP_S

    # -- spaces (cached: PettingZoo requires the identical object on every call) ---------
    def observation_space(self, agent: str) -> spaces.Box:  # type: ignore[override]
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Discrete:  # type: ignore[override]
        return self._act_space

    # -- episode -----------------------------------------------------------------------------
    @property
    def frame(self) -> int:
        return int(self._backend.t)

    @property
    def n_frames(self) -> int:
        return int(self._backend.n_frames)

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        """Start an episode.

        Args:
            seed: seeds the generator that draws the dialog when ``options`` names none. That
                draw is all the randomness there is: replay is deterministic, and so is the
                default simulator given a dialog (its noise is common random numbers keyed by
                corpus seed, dialog, speaker and frame, so the same actions reproduce an
                episode exactly). The generator is also passed to a custom ``simulator``
                factory, for simulators with randomness of their own.
            options: ``{"dialog": index or id, "start_frame": int}``; both optional.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = dict(options or {})
        idx = self._pick_dialog(options.get("dialog"))
        start = int(options.get("start_frame", 0))
        if self.mode == "replay":
            self._backend = _ReplayBackend(self.dialogs[idx])
        else:
            self._backend = self._simulator(idx, self._rng)
            header = getattr(self._backend, "header", None)
            if header is not None:
                self._sim_headers[idx] = header
        if not 0 <= start < self._backend.n_frames - 1:
            raise ValueError(f"start_frame {start} outside [0, {self._backend.n_frames - 1})")
        self.dialog_index, self.start_frame, self.steps = idx, start, 0
        self._feats = self._backend.reset(start)
        self._last_action, self._run = self._own_history(start)
        self.agents = list(self.possible_agents)
        return self._observations(), self._infos(done=False)

    def step(self, actions: Mapping[str, int]):
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        a = np.zeros(2, dtype=np.int64)
        for i, name in enumerate(self.possible_agents):
            if name not in actions:
                raise KeyError(f"missing action for {name}")
            a[i] = int(actions[name])
            if not 0 <= a[i] < self.n_actions:
                raise ValueError(f"{name}: action {a[i]} outside [0, {self.n_actions})")
        self._feats, rewards = self._backend.step(a)
        self.steps += 1
        # own-action state: the previous action and how long the current run has lasted
        self._run = np.where((a != 0) & (a == self._last_action), self._run + 1, np.where(a != 0, 1, 0))
        self._last_action = a
        truncated = self._backend.t >= self._backend.n_frames - 1 or (
            self.max_steps is not None and self.steps >= self.max_steps
        )
        obs = self._observations()
        rew = {name: float(rewards[i]) for i, name in enumerate(self.possible_agents)}
        term = {name: False for name in self.possible_agents}
        trunc = {name: bool(truncated) for name in self.possible_agents}
        infos = self._infos(done=truncated)
        if truncated:
            self.agents = []
        return obs, rew, term, trunc, infos

    def state(self) -> np.ndarray:
        """Global state: both speakers' own features at the current frame, concatenated."""
        return np.concatenate([self._feats[0], self._feats[1]]).astype(np.float32)

    def render(self) -> None:
        return None

    def close(self) -> None:
        self._backend = None

    # -- helpers -----------------------------------------------------------------------------
    def _pick_dialog(self, key: Any) -> int:
        if key is None:
            return int(self._rng.integers(self.n_dialogs)) if self.n_dialogs > 1 else 0
        if isinstance(key, str):
            ids = [d.dialog for d in self.dialogs]
            if key not in ids:
                raise KeyError(f"no dialog {key!r}; known: {ids}")
            return ids.index(key)
        key = int(key)
        if not 0 <= key < self.n_dialogs:
            raise IndexError(f"dialog index {key} outside [0, {self.n_dialogs})")
        return key

    def _own_history(self, start: int) -> tuple[np.ndarray, np.ndarray]:
        """Own-action state at ``start``: the action taken at ``start - 1`` and the length (in
        frames) of the non-"none" run it ends, from the actions before the episode (the
        recording's; the same the dataset's own-action columns are computed from)."""
        last = np.zeros(2, dtype=np.int64)
        run = np.zeros(2, dtype=np.int64)
        if start == 0 or not self.own_dim:
            return last, run
        hist = np.asarray(self._backend.history_actions(start), dtype=np.int64)
        for i in (0, 1):
            last[i] = hist[i, -1]
            if last[i] != 0:
                differs = np.flatnonzero(hist[i, ::-1] != last[i])
                run[i] = differs[0] if differs.size else start
        return last, run

    def _own_state(self, i: int) -> np.ndarray:
        own = np.zeros(self.own_dim, dtype=np.float32)
        own[self._last_action[i]] = 1.0
        run_s = self._run[i] * self._backend.hop_s
        own[self.n_actions] = min(run_s, self.mdp.own_action_max_run_s) / self.mdp.own_action_max_run_s
        return own

    def _observations(self) -> dict[str, np.ndarray]:
        out = {}
        for i, name in enumerate(self.possible_agents):
            obs = self._feats[1 - i]
            if self.own_dim:
                obs = np.concatenate([obs, self._own_state(i)])
            out[name] = np.asarray(obs, dtype=np.float32)
        return out

    def _infos(self, *, done: bool) -> dict[str, dict[str, int]]:
        t = self._backend.t
        rec = self._backend.recorded(t) if not done else np.full(2, NO_ACTION)
        return {
            name: {schema.INFO_RECORDED_ACTION: int(rec[i]), schema.INFO_FRAME: int(t),
                   schema.INFO_DIALOG: int(self.dialog_index)}
            for i, name in enumerate(self.possible_agents)
        }


def make_env(**kwargs: Any) -> DyadParallelEnv:
    """Entry point of ``dyad/Backchannel-v0`` (``pettingzoo.make("parallel", ENV_ID, **kwargs)``)."""
    return DyadParallelEnv(**kwargs)


def register() -> None:
    """Register ``dyad/Backchannel-v0`` with PettingZoo's registry (idempotent)."""
    try:
        from pettingzoo import parallel_registry
        from pettingzoo import register as pz_register
    except ImportError:  # pragma: no cover - older PettingZoo without a registry
        return
    if ENV_ID not in parallel_registry:
        pz_register("parallel", ENV_ID, entry_point="dyad.mdp.env:make_env")


register()
