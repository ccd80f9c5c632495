"""Q-networks: the paper's MLP, a recurrent (DRQN) variant, and per-agent routing.

The paper's Q-network is an MLP 209-100-25-N with ReLU (torchrl ``MLP``). A *policy layout*
decides which network a tuple goes through:

- **symmetric**: one network for every agent;
- **asymmetric**: one network per group (role, speaker or agent id). Each tuple only goes
  through its own group's network. torchrl's ``MultiAgentMLP(share_params=False)`` makes the
  same distinction but evaluates every agent's network on an ``[..., n_agents, F]`` layout;
  our tuples are one agent per row, so routing by id avoids ``n_groups`` times the compute.

The losses see the network through torchrl's ``QValueActor`` (keys ``action_value``,
``action``, ``chosen_action_value``). Outside training, :class:`QFunction` is the callable a
user or evaluator holds: ``q_values(td) -> [N, A]``.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import MLP, QValueActor

from dyad.mdp import schema

_ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


def make_mlp(in_features: int, n_actions: int, hidden: list[int] | tuple[int, ...] = (100, 25),
             activation: str = "relu") -> nn.Module:
    """The paper's feed-forward Q-network (209-100-25-N, ReLU by default).

    Args:
        in_features: observation size F.
        n_actions: number of discrete actions N.
        hidden: hidden layer sizes.
        activation: ``"relu"``, ``"tanh"`` or ``"elu"``.

    Examples:
        >>> net = make_mlp(209, 2)
        >>> net(torch.zeros(4, 209)).shape
        torch.Size([4, 2])
    """
    if activation not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {tuple(_ACTIVATIONS)}, got {activation!r}")
    return MLP(in_features=in_features, out_features=n_actions, num_cells=list(hidden),
               activation_class=_ACTIVATIONS[activation])


class RecurrentQNetwork(nn.Module):
    """DRQN-style Q-network: a GRU/LSTM over the observation sequence, then an MLP head.

    ``forward(observation [B, T, F], hidden=None) -> (q [B, T, A], hidden)``; ``hidden`` is the
    recurrent state (a tensor for GRU, a tuple for LSTM, batch on dim 1).

    Examples:
        >>> net = RecurrentQNetwork(209, 2, rnn_hidden=16)
        >>> q, h = net(torch.zeros(3, 10, 209))
        >>> q.shape, h.shape
        (torch.Size([3, 10, 2]), torch.Size([1, 3, 16]))
    """

    def __init__(self, in_features: int, n_actions: int, *, rnn_type: str = "gru",
                 rnn_hidden: int = 64, hidden: list[int] | tuple[int, ...] = (25,),
                 activation: str = "relu") -> None:
        super().__init__()
        rnn_cls = {"gru": nn.GRU, "lstm": nn.LSTM}[rnn_type]
        self.rnn = rnn_cls(in_features, rnn_hidden, batch_first=True)
        self.head = make_mlp(rnn_hidden, n_actions, hidden, activation)

    def forward(self, observation: torch.Tensor, hidden=None):
        out, hidden = self.rnn(observation, hidden)
        return self.head(out), hidden


def _index_hidden(hidden, mask):
    if hidden is None:
        return None
    if isinstance(hidden, tuple):
        return tuple(h[:, mask] for h in hidden)
    return hidden[:, mask]


class GroupedQNetwork(nn.Module):
    """Routes each row to its group's network (asymmetric) or to the single shared one.

    Args:
        make_base: builds one base network (called ``n_groups`` times, each with fresh weights).
        n_groups: 1 for a symmetric policy; the number of roles/speakers/agents otherwise.
        recurrent: the base networks are :class:`RecurrentQNetwork` (take and return ``hidden``).

    ``forward(observation, group=None)``: ``observation`` [B, F] (or [B, T, F] if recurrent),
    ``group`` [B] int64 ids in ``[0, n_groups)``.

    Examples:
        >>> per_role = GroupedQNetwork(lambda: make_mlp(209, 2), n_groups=2)   # asymmetric
        >>> per_role(torch.zeros(4, 209), torch.tensor([0, 1, 1, 0])).shape
        torch.Size([4, 2])
    """

    def __init__(self, make_base: Callable[[], nn.Module], n_groups: int = 1, *,
                 recurrent: bool = False) -> None:
        super().__init__()
        if n_groups < 1:
            raise ValueError(f"n_groups must be >= 1, got {n_groups}")
        self.nets = nn.ModuleList(make_base() for _ in range(n_groups))
        self.recurrent = recurrent
        # Which groups had training data: acting for a group never trained is an error, not a
        # silent use of random weights (per-speaker policies on a held-out speaker).
        self.register_buffer("trained_groups", torch.zeros(n_groups, dtype=torch.bool))

    @property
    def n_groups(self) -> int:
        return len(self.nets)

    def forward(self, observation: torch.Tensor, group: torch.Tensor | None = None, hidden=None):
        if self.n_groups == 1:
            return self.nets[0](observation, hidden) if self.recurrent else self.nets[0](observation)
        if group is None:
            raise ValueError("an asymmetric Q-network needs the group id of every row")
        group = group.reshape(-1)
        if self.recurrent:
            return self._forward_recurrent(observation, group, hidden)
        out = None
        for k, net in enumerate(self.nets):
            mask = group == k
            if not bool(mask.any()):
                continue
            q = net(observation[mask])
            if out is None:
                out = q.new_zeros(*observation.shape[:-1], q.shape[-1])
            out = out.index_put((mask,), q)
        if out is None:
            raise ValueError(f"group ids {group.unique().tolist()} outside [0, {self.n_groups})")
        return out

    def _forward_recurrent(self, observation, group, hidden):
        out, hid_out = None, None
        for k, net in enumerate(self.nets):
            mask = group == k
            if not bool(mask.any()):
                continue
            q, h = net(observation[mask], _index_hidden(hidden, mask))
            if out is None:
                out = q.new_zeros(*observation.shape[:-1], q.shape[-1])
                hs = h if isinstance(h, tuple) else (h,)
                hid_out = tuple(x.new_zeros(x.shape[0], observation.shape[0], x.shape[-1]) for x in hs)
            out = out.index_put((mask,), q)
            hs = h if isinstance(h, tuple) else (h,)
            # hidden states are [layers, batch, H]: route along the batch dimension
            hid_out = tuple(ho.transpose(0, 1).index_put((mask,), x.transpose(0, 1)).transpose(0, 1)
                            for ho, x in zip(hid_out, hs))
        if out is None:
            raise ValueError(f"group ids {group.unique().tolist()} outside [0, {self.n_groups})")
        hid = hid_out if len(hid_out) == 2 else hid_out[0]
        return out, hid


def make_qvalue_actor(qnet: nn.Module, group_key: str | None) -> QValueActor:
    """Wrap a feed-forward Q-network as a torchrl ``QValueActor``.

    ``qnet`` is a :class:`GroupedQNetwork` (``(observation, group) -> [B, A]``) or, for a
    symmetric policy, the single MLP itself (``observation -> [B, A]``, with ``group_key=None``).

    The actor reads ``observation`` (and ``group_key`` for asymmetric policies) and writes
    ``action_value`` [B, A], ``chosen_action_value`` and the greedy ``action``.
    """
    in_keys = [schema.OBSERVATION] if group_key is None else [schema.OBSERVATION, group_key]
    return QValueActor(qnet, in_keys=in_keys, action_space="categorical")


class QFunction(nn.Module):
    """The trained Q-function: ``q_values(td) -> [N, A]``.

    Reads ``observation`` and, for an asymmetric policy, the group id key (``role``,
    ``speaker`` or ``agent``). A recurrent Q-function additionally reads ``episode`` and
    ``frame`` and runs each episode in frame order from a zero state.

    Args:
        qnet: the network (its weights are used as they are, in eval mode, without gradients).
        group_key: the id key the policy routes on, ``None`` for a symmetric policy.
        n_actions: size of the action space.
        chunk_size: rows per forward pass (bounded memory on millions of tuples).

    Examples:
        >>> q = result.qnet.q_values(test_td)          # doctest: +SKIP
        >>> greedy = q.argmax(-1)                      # doctest: +SKIP
    """

    def __init__(self, qnet: GroupedQNetwork, group_key: str | None, n_actions: int,
                 chunk_size: int = 65_536) -> None:
        super().__init__()
        self.net = qnet
        self.group_key = group_key
        self.n_actions = n_actions
        self.chunk_size = chunk_size

    @property
    def recurrent(self) -> bool:
        return self.net.recurrent

    def _groups(self, td: TensorDictBase) -> torch.Tensor | None:
        if self.group_key is None:
            return None
        if self.group_key not in td.keys():
            raise KeyError(f"this asymmetric Q-function routes on {self.group_key!r}, "
                           "which the tensordict does not have")
        group = td.get(self.group_key).reshape(-1).long()
        bad = group[(group < 0) | (group >= self.net.n_groups)]
        if bad.numel() == 0:
            bad = group[~self.net.trained_groups[group]]
        if bad.numel():
            raise ValueError(
                f"no trained network for {self.group_key} ids {sorted(set(bad.tolist()))[:10]}: "
                f"an asymmetric policy on {self.group_key!r} can only act for groups seen in "
                "training (for held-out speakers use group_key='role' or a symmetric policy)")
        return group

    @torch.no_grad()
    def q_values(self, td: TensorDictBase, *, next_state: bool = False) -> torch.Tensor:
        """Q(s, .) for every row of ``td`` (``Q(s', .)`` of ``("next","observation")`` if
        ``next_state``). Returns float32 [N, A]."""
        key = schema.NEXT_OBSERVATION if next_state else schema.OBSERVATION
        if self.recurrent:
            q, q_next = self.q_and_next(td)
            return q_next if next_state else q
        obs = td.get(key)
        group = self._groups(td)
        was_training = self.net.training
        self.net.eval()
        try:
            out = []
            for start in range(0, obs.shape[0], self.chunk_size):
                sl = slice(start, start + self.chunk_size)
                x = torch.as_tensor(obs[sl], dtype=torch.float32)
                out.append(self.net(x, None if group is None else group[sl]))
            return torch.cat(out) if out else torch.empty(0, self.n_actions)
        finally:
            self.net.train(was_training)

    @torch.no_grad()
    def q_and_next(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``(Q(s, .), Q(s', .))`` for every row. For the recurrent network each episode is
        run in frame order; ``Q(s', .)`` is the output after also feeding the next observation
        of the row (equal to the next row's observation inside an episode)."""
        if not self.recurrent:
            return self.q_values(td), self.q_values(td, next_state=True)
        return _recurrent_q_and_next(self, td)

    def actor(self) -> QValueActor:
        """The trained network as a torchrl ``QValueActor`` (greedy policy), e.g. for torchrl
        environments and collectors: it reads ``observation`` (as the network was trained on
        it, i.e. standardised when the training data were) and the group id key of an
        asymmetric policy, and writes ``action_value``, ``chosen_action_value`` and ``action``.
        It shares this Q-function's weights (no copy) and, unlike :meth:`q_values`, does not
        check that the group was trained.

        Examples:
            >>> td = result.qnet.actor()(test_td.select("observation").clone())  # doctest: +SKIP
            >>> td["action"]                                                        # doctest: +SKIP
        """
        if self.recurrent:
            raise TypeError("QFunction.actor(): a recurrent Q-function needs its episode history; "
                            "use q_values(td) with episode and frame keys")
        net = self.net.nets[0] if self.group_key is None else self.net
        return make_qvalue_actor(net, self.group_key)

    def forward(self, td: TensorDictBase) -> torch.Tensor:
        return self.q_values(td)


def _recurrent_q_and_next(qf: QFunction, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    for key in (schema.EPISODE, schema.FRAME):
        if key not in td.keys():
            raise KeyError(f"a recurrent Q-function needs {key!r} to order each episode")
    episode = td.get(schema.EPISODE).reshape(-1)
    frame = td.get(schema.FRAME).reshape(-1)
    group = qf._groups(td)
    obs = torch.as_tensor(td.get(schema.OBSERVATION), dtype=torch.float32)
    nobs = torch.as_tensor(td.get(schema.NEXT_OBSERVATION), dtype=torch.float32)
    n = obs.shape[0]
    q = torch.empty(n, qf.n_actions)
    q_next = torch.empty(n, qf.n_actions)
    # Sort by (episode, frame); each episode is one sequence: obs_0 .. obs_{T-1}, then the
    # last row's next observation, so that the output at position t+1 is Q(s_{t+1}).
    order = torch.argsort(episode * (int(frame.max()) + 1 if n else 1) + frame, stable=True)
    ep_sorted = episode[order]
    bounds = torch.nonzero(torch.diff(ep_sorted) != 0).reshape(-1) + 1
    starts = torch.cat([torch.zeros(1, dtype=torch.long), bounds]) if n else torch.zeros(0, dtype=torch.long)
    ends = torch.cat([bounds, torch.tensor([n])]) if n else torch.zeros(0, dtype=torch.long)
    was_training = qf.net.training
    qf.net.eval()
    try:
        # episodes are run as a padded batch (padding at the end: a causal network's outputs at
        # valid positions do not see it), at most ~chunk_size padded rows per forward pass
        episodes = list(zip(starts.tolist(), ends.tolist()))
        i = 0
        while i < len(episodes):
            j, longest = i, 0
            while j < len(episodes):
                length = episodes[j][1] - episodes[j][0] + 1
                if j > i and (j - i + 1) * max(longest, length) > qf.chunk_size:
                    break
                longest = max(longest, length)
                j += 1
            batch = episodes[i:j]
            seq = obs.new_zeros(len(batch), longest, obs.shape[-1])
            for b, (s, e) in enumerate(batch):
                rows = order[s:e]
                seq[b, :e - s] = obs[rows]
                seq[b, e - s] = nobs[rows[-1]]
            g = None if group is None else group[order[torch.tensor([s for s, _ in batch])]]
            out, _ = qf.net(seq, g)
            for b, (s, e) in enumerate(batch):
                rows = order[s:e]
                q[rows] = out[b, :e - s]
                q_next[rows] = out[b, 1:e - s + 1]
            i = j
    finally:
        qf.net.train(was_training)
    return q, q_next
