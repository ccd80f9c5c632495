"""Offline collection: replay envs -> batches of schema tuples -> torchrl replay buffers.

:class:`OfflineCollector` is the path by which learners get data from dialogs that are not
(yet) a stored dataset, and the reference that the env and the dataset agree. It follows
torchrl's collector conventions: iterating yields TensorDict batches of
``frames_per_batch`` tuples (the last one may be shorter); given ``replay_buffer=`` it
extends the buffer instead and yields ``None``; ``total_frames=-1`` means one pass over every
dialog; ``state_dict`` / ``load_state_dict`` resume at a dialog boundary.

Two paths produce the same tensors:

- the **fast path** (default) builds all transitions of a dialog at once with the vectorised
  :func:`~dyad.mdp.tuples.dialog_tensordict` (no Python loop over frames);
- the **step path** (``fast=False``) resets a :class:`~dyad.mdp.env.DyadParallelEnv` on the
  dialog and steps it with each agent's recorded action (from ``infos``), one frame at a
  time, as an online collector would.

Rows come in the dataset's order (session, dialog, agent, frame) with the same id tables,
so collecting a corpus equals its :class:`~dyad.mdp.dataset.DyadDataset` row for row.

:class:`DatasetCollector` collects from a stored dataset instead: its batches are slices of
the memmap (no copy), optionally restricted to one group of a view, written into a torchrl
storage with one slice assignment each. It is how a fold's tuples reach the learners
(:func:`dyad.mdp.fold_data.collect_fold`).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np
import torch
from tensordict import TensorDict

from dyad.mdp import schema
from dyad.mdp.config import MdpConfig
from dyad.mdp.dataset import DialogHeader, DyadDataset, id_tables
from dyad.mdp.env import DyadParallelEnv
from dyad.mdp.tuples import DialogArrays, TrackIds, columns_to_td, dialog_tensordict
from dyad.timebase import DEFAULT_HOP_S


class OfflineCollector:
    """Turns replayed dialogs into schema batches.

    Args:
        dialogs: the dialogs (any order; collected in session order).
        action_names: the action space (index 0 = "none").
        mdp: MDP config (own-action state; default batch size).
        frames_per_batch: tuples per yielded batch (default ``mdp.collector_frames_per_batch``).
        total_frames: stop after this many tuples (``-1``: one pass over all dialogs).
        fast: use the vectorised path (``False``: step the env with the recorded actions).
        replay_buffer: if given, batches are written to it and the iterator yields ``None``.
        policy: step path only: ``(observations, infos) -> actions`` to act instead of the
            recorded actions. In replay mode the partner does not react, so tuples collected
            with a policy pair its actions with the recording's next states.

    Examples:
        >>> from torchrl.data import ReplayBuffer, LazyTensorStorage                 # doctest: +SKIP
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(10**6))                         # doctest: +SKIP
        >>> OfflineCollector(dialogs, action_names=("none", "laugh")).extend(rb)        # doctest: +SKIP
    """

    def __init__(
        self,
        dialogs: Sequence[DialogArrays],
        *,
        action_names: Sequence[str],
        mdp: MdpConfig | None = None,
        frames_per_batch: int | None = None,
        total_frames: int = -1,
        fast: bool = True,
        replay_buffer: Any = None,
        policy: Callable[[Mapping[str, np.ndarray], Mapping[str, Mapping[str, Any]]], Mapping[str, int]] | None = None,
    ) -> None:
        if not dialogs:
            raise ValueError("OfflineCollector needs at least one dialog")
        self.mdp = mdp or MdpConfig()
        self.action_names = tuple(action_names)
        self.n_actions = len(self.action_names)
        self.dialogs = sorted(dialogs, key=lambda d: (d.session, d.dialog))
        headers = [DialogHeader(d.dialog, d.session, d.speakers, d.roles, d.n_frames) for d in self.dialogs]
        self.tables = id_tables(headers)
        self._index = {name: {v: k for k, v in enumerate(vals)} for name, vals in self.tables.items()}
        self.frames_per_batch = int(frames_per_batch or self.mdp.collector_frames_per_batch)
        self.requested_frames_per_batch = self.frames_per_batch
        available = sum(d.n_transitions for d in self.dialogs)
        self.total_frames = available if total_frames is None or total_frames < 0 else min(int(total_frames), available)
        self.fast = fast
        self.replay_buffer = replay_buffer
        self.policy = policy
        if policy is not None and fast:
            raise ValueError("a policy needs the step path: pass fast=False")
        self._next_dialog = 0
        self._frames = 0
        self._env: DyadParallelEnv | None = None

    @classmethod
    def from_dataset(cls, ds: DyadDataset, *, dialogs: Sequence[str] | None = None, **kwargs: Any) -> "OfflineCollector":
        """Collect (replay) the dialogs of a stored dataset, e.g. to re-derive tuples with
        another ``mdp`` setting or to stream them through the env's step path."""
        names = list(dialogs) if dialogs is not None else list(ds.tables["dialog"])
        kwargs.setdefault("action_names", ds.action_names)
        return cls([ds.dialog_arrays(d) for d in names], **kwargs)

    # -- torchrl collector protocol ---------------------------------------------------------
    def __len__(self) -> int:
        return -(-self.total_frames // self.frames_per_batch)

    def __iter__(self) -> Iterator[TensorDict | None]:
        return self.iterator()

    def iterator(self) -> Iterator[TensorDict | None]:
        pending: list[TensorDict] = []
        n_pending = 0
        while self._frames < self.total_frames and self._next_dialog < len(self.dialogs):
            td = self.collect_dialog(self._next_dialog)
            self._next_dialog += 1
            take = min(td.shape[0], self.total_frames - self._frames)
            td = td[:take]
            self._frames += take
            pending.append(td)
            n_pending += take
            while n_pending >= self.frames_per_batch:
                batch, pending, n_pending = _split(pending, self.frames_per_batch)
                yield self._emit(batch)
        if n_pending:
            yield self._emit(torch.cat(pending, 0))

    def _emit(self, batch: TensorDict) -> TensorDict | None:
        if self.replay_buffer is not None:
            self.replay_buffer.extend(batch)
            return None
        return batch

    def extend(self, buffer: Any) -> int:
        """Write every remaining tuple into ``buffer`` (a replay buffer or storage); returns the count."""
        n = 0
        for batch in OfflineCollector._batches(self):
            if hasattr(buffer, "extend"):
                buffer.extend(batch)
            else:  # a bare torchrl Storage
                buffer.set(torch.arange(len(buffer), len(buffer) + batch.shape[0]), batch)
            n += batch.shape[0]
        return n

    def _batches(self) -> Iterator[TensorDict]:
        rb, self.replay_buffer = self.replay_buffer, None
        try:
            yield from self.iterator()
        finally:
            self.replay_buffer = rb

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        """Replay is deterministic; the seed only matters to a policy's own randomness."""
        return seed

    def state_dict(self) -> OrderedDict:
        return OrderedDict(next_dialog=self._next_dialog, frames=self._frames)

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        self._next_dialog = int(state_dict["next_dialog"])
        self._frames = int(state_dict["frames"])

    def reset(self) -> None:
        self._next_dialog = 0
        self._frames = 0

    def shutdown(self, timeout: float | None = None, close_env: bool = True, raise_on_error: bool = True) -> None:
        if self._env is not None and close_env:
            self._env.close()
        self._env = None

    # -- per dialog ----------------------------------------------------------------------------
    def track_ids(self, k: int) -> tuple[TrackIds, TrackIds]:
        d = self.dialogs[k]
        return tuple(
            TrackIds(agent=a, speaker=self._index["speaker"][d.speakers[a]], role=self._index["role"][d.roles[a]],
                     dialog=k, session=self._index["session"][d.session], episode=2 * k + a)
            for a in (0, 1)
        )  # type: ignore[return-value]

    def collect_dialog(self, k: int) -> TensorDict:
        """All tuples of dialog ``k`` (agent 0's trajectory, then agent 1's)."""
        if self.fast:
            return dialog_tensordict(
                self.dialogs[k], self.track_ids(k), own_action=self.mdp.own_action_state, n_actions=self.n_actions,
                max_run_s=self.mdp.own_action_max_run_s,
            )
        return self._step_dialog(k)

    def _step_dialog(self, k: int) -> TensorDict:
        if self._env is None:
            self._env = DyadParallelEnv(self.dialogs, mode="replay", action_names=self.action_names, mdp=self.mdp)
        env = self._env
        obs, infos = env.reset(options={"dialog": k})
        agents = list(env.possible_agents)
        F = env.n_features
        rows: dict[str, dict[Any, list]] = {a: {key: [] for key in ("obs", "act", "next", "rew", "trunc", "t")} for a in agents}
        t = 0
        while env.agents:
            actions = self.policy(obs, infos) if self.policy is not None else {a: infos[a][schema.INFO_RECORDED_ACTION] for a in agents}
            nobs, rew, term, trunc, infos = env.step(actions)
            for a in agents:
                r = rows[a]
                r["obs"].append(obs[a])
                r["act"].append(int(actions[a]))
                r["next"].append(nobs[a])
                r["rew"].append(rew[a])
                r["trunc"].append(trunc[a] or term[a])
                r["t"].append(t)
            obs = nobs
            t += 1
        ids = self.track_ids(k)
        hop = self.dialogs[k].hop_s
        parts = []
        for i, a in enumerate(agents):
            r = rows[a]
            o, no = np.stack(r["obs"]), np.stack(r["next"])
            n = o.shape[0]
            tt = np.asarray(r["t"], dtype=np.int64) + env.start_frame
            trunc_arr = np.asarray(r["trunc"], dtype=bool)[:, None]
            cols: dict[Any, np.ndarray] = {
                schema.OBSERVATION: o,  # partner features (+ own-action columns when on), as the env gives them
                schema.ACTION: np.asarray(r["act"], dtype=np.int64),
                schema.NEXT_OBSERVATION: no,
                schema.REWARD: np.asarray(r["rew"], dtype=np.float32)[:, None],
                schema.DONE: trunc_arr.copy(),
                schema.TERMINATED: np.zeros((n, 1), dtype=bool),
                schema.TRUNCATED: trunc_arr,
                schema.AGENT: np.full(n, ids[i].agent, dtype=np.int64),
                schema.SPEAKER: np.full(n, ids[i].speaker, dtype=np.int64),
                schema.ROLE: np.full(n, ids[i].role, dtype=np.int64),
                schema.DIALOG: np.full(n, ids[i].dialog, dtype=np.int64),
                schema.SESSION: np.full(n, ids[i].session, dtype=np.int64),
                schema.EPISODE: np.full(n, ids[i].episode, dtype=np.int64),
                schema.FRAME: tt,
                schema.TIME: ((tt + 1) * hop).astype(np.float32),
            }
            if env.own_dim:
                cols[schema.OWN_ACTION_STATE] = np.ascontiguousarray(o[:, F:])
                cols[schema.NEXT_OWN_ACTION_STATE] = np.ascontiguousarray(no[:, F:])
            parts.append(columns_to_td(cols))
        return torch.cat(parts, 0)


class DatasetCollector:
    """Stored dataset rows -> schema batches -> torchrl storages: the learners' data path.

    The stored-dataset twin of :class:`OfflineCollector`: the tuples already exist in the
    memory-mapped dataset, so each batch is a slice of the memmap (**no copy**) of at most
    ``frames_per_batch`` rows, never spanning two of ``rows``; with a view (``view`` =
    ``"role"`` / ``"speaker"`` and ``view_key``) only that group's rows are kept (a gather).
    The one copy is the write into the storage ``extend`` fills. Same collector protocol as
    :class:`OfflineCollector` (iterate, ``replay_buffer=``, ``extend``, ``state_dict``,
    ``reset``, ``shutdown``).

    Args:
        ds: the dataset.
        rows: row ranges of ``ds.td`` to collect, in this order (default: every row), e.g.
            a fold's training sessions.
        view: ``"pooled"`` (every row), ``"role"`` or ``"speaker"``.
        view_key: with a role / speaker view, the group kept (a name of ``ds.tables[view]``
            or its index); ``None`` keeps every group.
        frames_per_batch: rows per batch (default ``mdp.collector_frames_per_batch``).
        mdp: MDP config (default batch size).
        replay_buffer: if given, batches are written to it and the iterator yields ``None``.

    Examples:
        >>> from torchrl.data import LazyTensorStorage                             # doctest: +SKIP
        >>> col = DatasetCollector(ds, [ds.session_rows("Ses02")])                 # doctest: +SKIP
        >>> storage = LazyTensorStorage(col.n_rows); col.extend(storage)           # doctest: +SKIP
    """

    def __init__(
        self,
        ds: DyadDataset,
        rows: Sequence[slice] | None = None,
        *,
        view: str = "pooled",
        view_key: int | str | None = None,
        frames_per_batch: int | None = None,
        mdp: MdpConfig | None = None,
        replay_buffer: Any = None,
    ) -> None:
        from dyad.mdp.folds import view_mask

        self.ds = ds
        self.mdp = mdp or MdpConfig()
        n = len(ds)
        self.rows = [slice(*r.indices(n)[:2]) for r in (rows if rows is not None else [slice(0, n)])]
        self.view, self.view_key = view, view_key
        self.frames_per_batch = int(frames_per_batch or self.mdp.collector_frames_per_batch)
        if self.frames_per_batch < 1:
            raise ValueError(f"frames_per_batch must be >= 1, got {self.frames_per_batch}")
        self.replay_buffer = replay_buffer
        self._mask_of = None
        if view_key is not None or view != "pooled":
            if view_key is None:  # a view kind without a key keeps every group: the pooled rows
                view_mask(ds.td[:0], view, 0, tables=ds.tables)  # still validates the kind
            else:
                view_mask(ds.td[:0], view, view_key, tables=ds.tables)  # validates kind and key now
                self._mask_of = lambda td: view_mask(td, view, view_key, tables=ds.tables)
        self._chunks = [(a, min(a + self.frames_per_batch, r.stop)) for r in self.rows
                        for a in range(r.start, r.stop, self.frames_per_batch)]
        self._next = 0
        self._n_rows: int | None = None

    @property
    def n_rows(self) -> int:
        """How many rows one pass yields (after the view's selection)."""
        if self._n_rows is None:
            if self._mask_of is None:
                self._n_rows = sum(r.stop - r.start for r in self.rows)
            else:  # reads only the id column of the selected rows
                self._n_rows = sum(int(self._mask_of(self.ds.td[r]).sum()) for r in self.rows)
        return self._n_rows

    def row_index(self) -> torch.Tensor:
        """Dataset row ids of the collected rows, in collection order."""
        parts = []
        for r in self.rows:
            idx = torch.arange(r.start, r.stop)
            parts.append(idx if self._mask_of is None else idx[self._mask_of(self.ds.td[r])])
        return torch.cat(parts) if parts else torch.zeros(0, dtype=torch.int64)

    def __len__(self) -> int:
        return len(self._chunks)

    def __iter__(self) -> Iterator[TensorDict | None]:
        return self.iterator()

    def iterator(self) -> Iterator[TensorDict | None]:
        while self._next < len(self._chunks):
            a, b = self._chunks[self._next]
            self._next += 1
            batch = self.ds.td[a:b]  # a view of the memmap
            if self._mask_of is not None:
                batch = batch[self._mask_of(batch)]
                if batch.shape[0] == 0:
                    continue
            if self.replay_buffer is not None:
                self.replay_buffer.extend(batch)
                yield None
            else:
                yield batch

    def extend(self, buffer: Any) -> int:
        """Write every remaining row into ``buffer``; returns the count.

        A bare torchrl storage (e.g. ``LazyTensorStorage(n_rows)``) is written with one slice
        assignment per batch, after its current length (no index tensors); a replay buffer
        through its ``extend``.
        """
        rb, self.replay_buffer = self.replay_buffer, None
        n = 0
        try:
            for batch in self.iterator():
                k = batch.shape[0]
                if hasattr(buffer, "extend"):
                    buffer.extend(batch)
                else:
                    start = len(buffer)
                    buffer.set(slice(start, start + k), batch)
                n += k
        finally:
            self.replay_buffer = rb
        return n

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        """Collection from a stored dataset is deterministic."""
        return seed

    def state_dict(self) -> OrderedDict:
        return OrderedDict(next_batch=self._next)

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        self._next = int(state_dict["next_batch"])

    def reset(self) -> None:
        self._next = 0

    def shutdown(self, timeout: float | None = None, close_env: bool = True, raise_on_error: bool = True) -> None:
        """Nothing to release (no env, no worker)."""


def _split(pending: list[TensorDict], n: int) -> tuple[TensorDict, list[TensorDict], int]:
    """Take the first ``n`` rows of the pending parts; return them, the rest and its size."""
    out, rest, need = [], [], n
    for td in pending:
        if need == 0:
            rest.append(td)
        elif td.shape[0] <= need:
            out.append(td)
            need -= td.shape[0]
        else:
            out.append(td[:need])
            rest.append(td[need:])
            need = 0
    return torch.cat(out, 0), rest, sum(t.shape[0] for t in rest)


def online_id_tables(env: DyadParallelEnv) -> dict[str, list[str]]:
    """The id tables :func:`grouped_to_schema` uses for ``env`` by default: :func:`id_tables`
    of the dialogs the env knows, in session order (in replay mode exactly the tables of
    :class:`OfflineCollector` and of the dataset built from the same dialogs)."""
    known = [h for h in env.dialog_headers() if h is not None]
    return id_tables(sorted(known, key=lambda h: (h.session, h.dialog)))


def grouped_to_schema(td: TensorDict, *, env: DyadParallelEnv | None = None,
                      tables: Mapping[str, Sequence[str]] | None = None, hop_s: float | None = None,
                      episode_offset: int = 0, group: str = schema.ENV_AGENT_PREFIX,
                      n_features: int | None = None) -> TensorDict:
    """Flatten a torchrl rollout/collection of the wrapped env into schema rows.

    torchrl's ``PettingZooWrapper`` groups both agents (``td[group, "observation"]`` is
    ``[n, 2, F]``); the learners read the schema's flat rows. This turns ``[n]`` steps into
    ``[2n]`` rows, agent 0's then agent 1's, with ``agent``, ``frame`` and ``time`` from the
    infos.

    Ids: given ``env`` (the unwrapped :class:`DyadParallelEnv`), the env's dialog index in the
    infos is mapped through the env's dialog headers (:meth:`DyadParallelEnv.dialog_header`)
    to ``dialog``, ``session``, ``speaker`` and ``role`` indices into ``tables`` (default
    :func:`online_id_tables`: in replay mode the tables of the dataset / ``OfflineCollector``
    of the same dialogs; pass a dataset's ``ds.tables`` to index into it). In simulated mode
    the env knows a dialog once it has been reset onto it, so pass ``tables`` for ids that stay
    the same across batches. Without ``env``, or for a dialog it does not know, ``dialog`` is
    the env's index and ``speaker``, ``role``, ``session`` are ``-1``.

    Episodes: a step starts a new trajectory at the first row, after a done step, and where
    the dialog changes or the frame does not follow on; with torchrl's collectors, whose
    batches carry ``("collector", "traj_ids")``, those ids are used instead (so a trajectory
    cut by a batch boundary keeps its id). Trajectory ``j`` (counted from 0 in ``td``, or the
    collector's id) of agent ``a`` gets ``episode = episode_offset + 2 * j + a``: distinct per
    rollout and agent; to keep them distinct across calls pass
    ``episode_offset = int(rows["episode"].max()) + 1`` of the previous call.

    ``observation`` is the env's observation as is (with the own-action state on, partner
    features then own-action columns, like the dataset's); pass ``n_features`` (the partner
    feature count) to also fill the separate ``own_action_state`` keys from its tail.

    Args:
        td: ``[n]`` steps from ``PettingZooWrapper(env).rollout`` or a torchrl collector.
        env: the unwrapped env, for the ids (``wrapped._env`` is torchrl's handle to it).
        tables: id tables to index into (default :func:`online_id_tables` of ``env``).
        hop_s: the frame hop for ``time`` (default ``env.hop_s``, else
            :data:`dyad.timebase.DEFAULT_HOP_S`).
        episode_offset: added to every episode id.
        group: the wrapper's agent group.
        n_features: the partner feature count (see above).

    Examples:
        >>> roll = wrapped_env.rollout(1000, policy)                          # doctest: +SKIP
        >>> rows = grouped_to_schema(roll, env=env)                           # doctest: +SKIP
        >>> more = grouped_to_schema(roll2, env=env, episode_offset=int(rows["episode"].max()) + 1)  # doctest: +SKIP
    """
    keys = schema.group_keys(group)
    obs = td.get(keys.observation)
    nxt = td.get(keys.next_observation)
    n, n_agents = obs.shape[0], obs.shape[1]
    F = n_features if n_features is not None else obs.shape[-1]
    if hop_s is None:
        hop_s = env.hop_s if env is not None else DEFAULT_HOP_S
    frame = td.get(keys.frame).round().long()
    env_dialog = td.get(keys.dialog).round().long()
    trunc_all = td.get(keys.truncated).bool().reshape(n, n_agents)
    term_all = td.get(keys.terminated).bool().reshape(n, n_agents)
    traj = _trajectories(td, env_dialog[:, 0], frame[:, 0], (trunc_all | term_all).any(-1))
    ids = _online_ids(env, tables, env_dialog, n_agents)
    parts = []
    for a in range(n_agents):
        trunc = trunc_all[:, a : a + 1]
        term = term_all[:, a : a + 1]
        out = TensorDict(
            {
                schema.OBSERVATION: obs[:, a],
                schema.ACTION: td.get(keys.action)[:, a].long(),
                schema.NEXT_OBSERVATION: nxt[:, a],
                schema.REWARD: td.get(keys.reward)[:, a].float(),
                schema.DONE: trunc | term,
                schema.TERMINATED: term,
                schema.TRUNCATED: trunc,
                schema.AGENT: torch.full((n,), a, dtype=torch.int64),
                schema.SPEAKER: ids["speaker"][:, a],
                schema.ROLE: ids["role"][:, a],
                schema.SESSION: ids["session"][:, a],
                schema.DIALOG: ids["dialog"][:, a],
                schema.EPISODE: int(episode_offset) + n_agents * traj + a,
                schema.FRAME: frame[:, a],
                schema.TIME: ((frame[:, a] + 1).double() * hop_s).float(),
            },
            batch_size=[n],
        )
        if F < obs.shape[-1]:
            out.set(schema.OWN_ACTION_STATE, obs[:, a, F:])
            out.set(schema.NEXT_OWN_ACTION_STATE, nxt[:, a, F:])
        parts.append(out)
    return torch.cat(parts, 0)


#: torchrl collectors' per-step trajectory id (``SyncDataCollector`` / ``Collector`` batches).
COLLECTOR_TRAJ_IDS = ("collector", "traj_ids")


def _trajectories(td: TensorDict, dialog: torch.Tensor, frame: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
    """``[n]`` trajectory number of each step (see :func:`grouped_to_schema`)."""
    traj = td.get(COLLECTOR_TRAJ_IDS, None)
    if traj is not None:
        return traj.reshape(traj.shape[0], -1)[:, 0].long()
    n = frame.shape[0]
    start = torch.zeros(n, dtype=torch.bool)
    if n:
        start[0] = True
        start[1:] = done[:-1] | (dialog[1:] != dialog[:-1]) | (frame[1:] != frame[:-1] + 1)
    return torch.cumsum(start.long(), 0) - 1


def _online_ids(env: DyadParallelEnv | None, tables: Mapping[str, Sequence[str]] | None, env_dialog: torch.Tensor,
                n_agents: int) -> dict[str, torch.Tensor]:
    """``[n, n_agents]`` dialog / session / speaker / role ids of each step's agents."""
    unknown = torch.full(env_dialog.shape, -1, dtype=torch.int64)
    out = {"dialog": env_dialog.clone(), "session": unknown.clone(), "speaker": unknown.clone(), "role": unknown.clone()}
    if env is None:
        return out
    tables = dict(tables) if tables is not None else online_id_tables(env)
    index = {name: {v: k for k, v in enumerate(tables.get(name, ()))} for name in ("dialog", "session", "speaker", "role")}

    def lookup(table: str, name: str) -> int:
        try:
            return index[table][name]
        except KeyError:
            raise KeyError(f"grouped_to_schema: {table} {name!r} is not in the id tables {list(tables.get(table, ()))}") from None

    for d in torch.unique(env_dialog).tolist():
        h = env.dialog_header(int(d)) if 0 <= d < env.n_dialogs else None
        if h is None:
            continue
        rows = env_dialog == d
        for a in range(n_agents):
            sel = rows[:, a]
            out["dialog"][sel, a] = lookup("dialog", h.dialog)
            out["session"][sel, a] = lookup("session", h.session)
            out["speaker"][sel, a] = lookup("speaker", h.speakers[a])
            out["role"][sel, a] = lookup("role", h.roles[a])
    return out
