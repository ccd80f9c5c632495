"""Per-dialog arrays and the vectorised tuple construction every MDP path shares.

The core of the MDP stage works on :class:`DialogArrays`: for one dialog, each speaker's own
per-frame features, each agent's action labels and each agent's reward. The dataset builder,
the offline collector's fast path and the replay env all turn these into tuples with the
functions here, so the three cannot disagree.

Alignment (documented in ``docs/schema.md``): with ``T`` frames, agent ``i`` gets ``T - 1``
transitions ``t = 0 .. T-2``:

- ``observation``            = features of the partner ``1 - i`` at frame ``t`` (followed by
  the agent's own-action columns when ``mdp.own_action_state`` is on)
- ``action``                 = label of agent ``i`` at frame ``t``
- ``("next","observation")`` = partner features at ``t + 1``
- ``("next","reward")``      = reward of agent ``i`` (= the partner's pace) at ``t + 1``
- ``("next","truncated")``   = ``t == T - 2`` (the recording ends); ``terminated`` is never set.

The reward is read at ``t + 1`` because pace at frame ``t`` is stamped at the end of frame
``t`` and so cannot reflect an action taken during frame ``t``; the first frame at which the
partner's engagement can respond is ``t + 1``, the same instant as ``s_{t+1}``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from tensordict import TensorDict

from dyad.mdp import schema
from dyad.timebase import DEFAULT_HOP_S


class MdpError(ValueError):
    """Bad input to the MDP stage (always names the dialog)."""


@dataclass
class DialogArrays:
    """Everything the MDP needs from one dialog, as arrays.

    Args:
        dialog: dialog id.
        session: session id (the LOSO unit).
        speakers: the two speaker ids, in agent order.
        roles: the two roles, in agent order.
        features: per speaker, that speaker's OWN features (T, F) float32. Agent ``i``
            observes ``features[1 - i]``. May be memory-mapped caches (never copied whole).
        actions: (2, T) int64, row ``i`` = agent ``i``'s action labels.
        rewards: (2, T) float32, row ``i`` = agent ``i``'s reward (its partner's pace).
        hop_s: frame hop in seconds.
        metadata: free-form extras carried along (e.g. the simulator's state path).

    Examples:
        >>> import numpy as np
        >>> a = DialogArrays("d0", "s0", ("A", "B"), ("F", "M"),
        ...                  (np.zeros((5, 3), np.float32), np.ones((5, 3), np.float32)),
        ...                  np.zeros((2, 5), np.int64), np.zeros((2, 5), np.float32))
        >>> a.n_frames, a.n_transitions
        (5, 8)
    """

    dialog: str
    session: str
    speakers: tuple[str, str]
    roles: tuple[str, str]
    features: tuple[np.ndarray, np.ndarray]
    actions: np.ndarray
    rewards: np.ndarray
    hop_s: float = DEFAULT_HOP_S
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.speakers = tuple(str(s) for s in self.speakers)  # type: ignore[assignment]
        self.roles = tuple(str(r) for r in self.roles)  # type: ignore[assignment]
        self.features = tuple(self.features)  # type: ignore[assignment]
        self.actions = np.asarray(self.actions)
        self.rewards = np.asarray(self.rewards)
        validate(self)

    @property
    def n_frames(self) -> int:
        return int(self.features[0].shape[0])

    @property
    def n_features(self) -> int:
        return int(self.features[0].shape[1])

    @property
    def n_transitions(self) -> int:
        """Tuples for both agents together: ``2 * (T - 1)``."""
        return 2 * (self.n_frames - 1)


def validate(a: DialogArrays) -> None:
    """Check shapes and dtypes; raise :class:`MdpError` naming the dialog on bad input."""
    where = f"dialog {a.dialog!r} (session {a.session!r})"
    if len(a.speakers) != 2 or len(a.roles) != 2 or len(a.features) != 2:
        raise MdpError(f"{where}: a dyad needs 2 speakers, roles and feature arrays")
    for i, f in enumerate(a.features):
        if f.ndim != 2:
            raise MdpError(f"{where}: features of speaker {i} must be (T, F), got shape {f.shape}")
    t0, t1 = a.features[0].shape[0], a.features[1].shape[0]
    if t0 == 0 or t1 == 0:
        raise MdpError(f"{where}: no frames (features have {t0} and {t1} rows)")
    if a.features[0].shape != a.features[1].shape:
        raise MdpError(
            f"{where}: the speakers' feature arrays differ in shape: {a.features[0].shape} vs {a.features[1].shape}"
        )
    T = t0
    if T < 2:
        raise MdpError(f"{where}: needs at least 2 frames for one transition, got {T}")
    if a.actions.shape != (2, T):
        raise MdpError(f"{where}: actions must be (2, {T}) to match the features, got {a.actions.shape}")
    if a.rewards.shape != (2, T):
        raise MdpError(
            f"{where}: rewards must be (2, {T}) to match the {T} feature frames, got {a.rewards.shape}"
        )
    if not np.issubdtype(a.actions.dtype, np.integer):
        raise MdpError(f"{where}: actions must be integer labels, got dtype {a.actions.dtype}")
    if a.actions.min() < 0:
        raise MdpError(f"{where}: negative action label {int(a.actions.min())}")
    if not np.all(np.isfinite(a.rewards)):
        raise MdpError(f"{where}: rewards contain NaN or inf")


def own_action_features(actions: np.ndarray, n_actions: int, hop_s: float, max_run_s: float) -> np.ndarray:
    """The optional own-action state for every frame of one agent, (T, n_actions + 1) float32.

    Row ``t`` describes what the agent did *before* frame ``t``: a one-hot of its action at
    ``t - 1`` ("none" before the first frame) and how long it had then been in that non-"none"
    action, ``min(run_s, max_run_s) / max_run_s``. It never looks at the action at ``t``
    itself, so it is known when the agent decides at ``t``.

    Examples:
        >>> own_action_features(np.array([0, 1, 1, 0]), 2, 0.5, 1.0)[:, 2].tolist()
        [0.0, 0.0, 0.5, 1.0]
    """
    actions = np.asarray(actions, dtype=np.int64)
    T = actions.shape[0]
    prev = np.zeros(T, dtype=np.int64)
    prev[1:] = actions[:-1]
    out = np.zeros((T, n_actions + 1), dtype=np.float32)
    out[np.arange(T), np.clip(prev, 0, n_actions - 1)] = 1.0
    # run length of `actions` ending at each frame (same label as the frame before resets it)
    run = np.ones(T, dtype=np.int64)
    if T > 1:
        change = np.empty(T, dtype=bool)
        change[0] = True
        change[1:] = actions[1:] != actions[:-1]
        start = np.maximum.accumulate(np.where(change, np.arange(T), 0))
        run = np.arange(T) - start + 1
    run = np.where(actions != 0, run, 0)
    prev_run = np.zeros(T, dtype=np.float64)
    prev_run[1:] = run[:-1] * hop_s
    out[:, n_actions] = (np.minimum(prev_run, max_run_s) / max_run_s).astype(np.float32)
    return out


def own_action_names(action_names: Sequence[str]) -> list[str]:
    """Names of the own-action columns appended to the observation (``A + 1`` of them).

    Examples:
        >>> own_action_names(("none", "laugh"))
        ['own_prev_none', 'own_prev_laugh', 'own_run']
    """
    return [f"own_prev_{a}" for a in action_names] + ["own_run"]


@dataclass(frozen=True)
class TrackIds:
    """Dataset-level integer ids of one (dialog, agent) trajectory."""

    agent: int
    speaker: int
    role: int
    dialog: int
    session: int
    episode: int


def track_columns(
    arrays: DialogArrays,
    agent: int,
    ids: TrackIds,
    *,
    own_action: bool = False,
    n_actions: int | None = None,
    max_run_s: float = 10.0,
    rows: slice | None = None,
) -> dict[Any, np.ndarray]:
    """Numpy columns (schema key -> array) of one agent's transitions, optionally a row range.

    ``rows`` selects transitions ``t`` in ``range(T - 1)``; reading only those rows of a
    memory-mapped feature cache keeps the builder's memory bounded.
    """
    T = arrays.n_frames
    start, stop, _ = (rows or slice(0, T - 1)).indices(T - 1)
    n = stop - start
    partner = arrays.features[1 - agent]
    obs = np.asarray(partner[start : stop + 1], dtype=np.float32)
    t = np.arange(start, stop, dtype=np.int64)
    truncated = np.zeros((n, 1), dtype=bool)
    if stop == T - 1 and n > 0:
        truncated[-1, 0] = True
    own = None
    if own_action:
        if n_actions is None:
            raise ValueError("own_action=True needs n_actions")
        own = own_action_features(arrays.actions[agent], n_actions, arrays.hop_s, max_run_s)[start : stop + 1]
        # what the learner sees: partner features followed by the own-action columns
        obs = np.concatenate([obs, own], axis=1)
    cols: dict[Any, np.ndarray] = {
        schema.OBSERVATION: obs[:-1],
        schema.ACTION: np.asarray(arrays.actions[agent, start:stop], dtype=np.int64),
        schema.NEXT_OBSERVATION: obs[1:],
        schema.REWARD: np.asarray(arrays.rewards[agent, start + 1 : stop + 1], dtype=np.float32)[:, None],
        schema.DONE: truncated.copy(),
        schema.TERMINATED: np.zeros((n, 1), dtype=bool),
        schema.TRUNCATED: truncated,
        schema.AGENT: np.full(n, ids.agent, dtype=np.int64),
        schema.SPEAKER: np.full(n, ids.speaker, dtype=np.int64),
        schema.ROLE: np.full(n, ids.role, dtype=np.int64),
        schema.DIALOG: np.full(n, ids.dialog, dtype=np.int64),
        schema.SESSION: np.full(n, ids.session, dtype=np.int64),
        schema.EPISODE: np.full(n, ids.episode, dtype=np.int64),
        schema.FRAME: t,
        schema.TIME: ((t + 1) * arrays.hop_s).astype(np.float32),
    }
    if own is not None:
        cols[schema.OWN_ACTION_STATE] = own[:-1]
        cols[schema.NEXT_OWN_ACTION_STATE] = own[1:]
    return cols


def columns_to_td(cols: Mapping[Any, np.ndarray]) -> TensorDict:
    """Wrap numpy columns into a TensorDict [n] (zero-copy from numpy)."""
    n = next(iter(cols.values())).shape[0]
    td = TensorDict({}, batch_size=[n])
    for key, value in cols.items():
        td.set(key, torch.from_numpy(np.ascontiguousarray(value)))
    return td


def dialog_tensordict(
    arrays: DialogArrays,
    ids: Sequence[TrackIds],
    *,
    own_action: bool = False,
    n_actions: int | None = None,
    max_run_s: float = 10.0,
) -> TensorDict:
    """All transitions of one dialog, agent 0's trajectory then agent 1's: TensorDict [2(T-1)].

    This is the vectorised fast path: one call per dialog, no Python loop over frames.
    """
    parts = [
        columns_to_td(track_columns(arrays, a, ids[a], own_action=own_action, n_actions=n_actions, max_run_s=max_run_s))
        for a in (0, 1)
    ]
    return torch.cat(parts, 0)


def schema_row_spec(n_features: int, *, own_action: bool = False, n_actions: int | None = None) -> TensorDict:
    """A single zero row with every schema key's dtype and per-row shape (for preallocation).

    ``n_features`` counts the partner's features; with ``own_action`` the observation is
    ``n_features + n_actions + 1`` wide (the own-action columns appended).
    """
    if own_action and n_actions is None:
        raise ValueError("own_action=True needs n_actions")
    width = n_features + (n_actions + 1 if own_action else 0)
    row = TensorDict(
        {
            schema.OBSERVATION: torch.zeros(width, dtype=torch.float32),
            schema.ACTION: torch.zeros((), dtype=torch.int64),
            schema.NEXT_OBSERVATION: torch.zeros(width, dtype=torch.float32),
            schema.REWARD: torch.zeros(1, dtype=torch.float32),
            schema.DONE: torch.zeros(1, dtype=torch.bool),
            schema.TERMINATED: torch.zeros(1, dtype=torch.bool),
            schema.TRUNCATED: torch.zeros(1, dtype=torch.bool),
            schema.TIME: torch.zeros((), dtype=torch.float32),
        },
        batch_size=[],
    )
    for key in schema.ID_KEYS:
        row.set(key, torch.zeros((), dtype=torch.int64))
    if own_action:
        row.set(schema.OWN_ACTION_STATE, torch.zeros(n_actions + 1, dtype=torch.float32))
        row.set(schema.NEXT_OWN_ACTION_STATE, torch.zeros(n_actions + 1, dtype=torch.float32))
    return row


def check_tuples(td: TensorDict, *, n_features: int | None = None, n_actions: int | None = None) -> None:
    """Check that a TensorDict follows the schema; raise :class:`MdpError` saying what is wrong.

    For data built elsewhere (your own corpus pipeline, an online collection) before handing
    it to the learners. Checks every key's presence, dtype and per-row shape, that ``done`` is
    ``terminated | truncated``, and optionally the observation width (``n_features``: what a
    learner sees, own-action columns included) and the action range.

    Examples:
        >>> check_tuples(dataset.td, n_actions=2)                              # doctest: +SKIP
    """
    if td.batch_dims != 1:
        raise MdpError(f"tuples must be a 1-D batch [N], got batch size {tuple(td.batch_size)}")
    F = n_features if n_features is not None else (
        td.get(schema.OBSERVATION).shape[-1] if schema.OBSERVATION in td.keys() else None)
    own = td.get(schema.OWN_ACTION_STATE).shape[-1] if schema.OWN_ACTION_STATE in td.keys() else 0
    spec = schema_row_spec(max((F or 0) - own, 0), own_action=bool(own), n_actions=own - 1 if own else None)
    problems = []
    for key in spec.keys(True, True):
        want = spec.get(key)
        if key not in td.keys(True, True):
            problems.append(f"missing {key!r}")
            continue
        got = td.get(key)
        if got.dtype != want.dtype:
            problems.append(f"{key!r} has dtype {got.dtype}, expected {want.dtype}")
        if tuple(got.shape[1:]) != tuple(want.shape):
            problems.append(f"{key!r} has per-row shape {tuple(got.shape[1:])}, expected {tuple(want.shape)}")
    if not problems:
        done, term, trunc = td.get(schema.DONE), td.get(schema.TERMINATED), td.get(schema.TRUNCATED)
        if not torch.equal(done, term | trunc):
            problems.append("('next', 'done') is not terminated | truncated")
        if n_actions is not None:
            a = td.get(schema.ACTION)
            if a.numel() and (int(a.min()) < 0 or int(a.max()) >= n_actions):
                problems.append(f"actions outside [0, {n_actions}): min {int(a.min())}, max {int(a.max())}")
    if problems:
        raise MdpError("not in the tuple schema (dyad/mdp/schema.py): " + "; ".join(problems))
