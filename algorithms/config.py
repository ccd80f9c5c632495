"""Configuration of the batch RL algorithms and of the per-agent policy layout.

Every algorithm of the paper's ablation is a *configuration of shared parts*, not a separate
training loop (``docs/algorithms.md``):

==============  =============  ============  =================  ===================
algorithm       ``objective``  ``target``    ``sampling``       ``optimizer``
==============  =============  ============  =================  ===================
NFQ             ``td``         ``iteration`` ``epoch``          ``adam`` / ``rprop``
offline DQN     ``td``         ``network``   ``uniform``        ``adam``
batch-DQN       ``td``         ``network``   ``policy_filtered````adam``
DRQN            ``td``         ``network``   ``slices``         ``adam``
discrete CQL    ``cql``        ``network``   ``uniform``        ``adam``
BC              ``bc``         ``none``      ``uniform``        ``adam``
==============  =============  ============  =================  ===================

**Epoch** (all algorithms): one *pass-equivalent* over the training set, i.e.
``ceil(N / batch_size)`` gradient steps for minibatch training (``N`` = training tuples), or one
full-batch step for Rprop. Epochs are what the paper's Figure 2 puts on its x axis, and what
makes NFQ, offline DQN and batch-DQN comparable: the same number of tuples went through a
gradient update.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

OBJECTIVES = ("td", "cql", "bc")
TARGETS = ("network", "iteration", "none")
SAMPLINGS = ("uniform", "epoch", "policy_filtered", "slices")
OPTIMIZERS = ("adam", "rprop")
LOSS_FUNCTIONS = ("smooth_l1", "l2", "l1")
LOGGERS = ("csv", "tensorboard", "none")
RNN_TYPES = ("gru", "lstm")
POLICY_KINDS = ("symmetric", "asymmetric")
GROUP_KEYS = ("role", "speaker", "agent")


@dataclass
class AlgorithmConfig:
    """One batch RL algorithm, as a combination of shared parts.

    Attributes:
        name: label used in logs, checkpoints and the history (e.g. ``"batch_dqn"``).
        objective: ``"td"`` Bellman control loss (NFQ, DQN, batch-DQN, DRQN); ``"cql"`` the TD
            loss plus the conservative penalty of discrete CQL (torchrl ``DiscreteCQLLoss``);
            ``"bc"`` behaviour cloning (cross-entropy of the network's outputs read as logits
            against the logged action).
        target: where the bootstrap target comes from. ``"network"``: a separate target
            network copied from the online one every ``target_update_interval`` gradient steps
            (torchrl ``HardUpdate``). ``"iteration"``: NFQ (Riedmiller 2005); at the start of
            each iteration k the targets ``r + gamma * max_a' Q_k(s', a')`` are computed over
            the whole training set with ``Q_k`` frozen, then ``Q_{k+1}`` is fitted to them for
            ``iteration_epochs`` epochs. ``"none"``: no bootstrap (BC only).
        sampling: how training tuples reach the update. ``"uniform"``: minibatches drawn
            uniformly with replacement from the batch (offline DQN). ``"epoch"``: exact passes,
            each a fresh permutation (NFQ). ``"policy_filtered"``: the paper's batch-DQN: a
            minibatch of ``push_batch_size`` tuples is drawn from the batch, only those whose
            logged action agrees with the current epsilon-greedy action enter a small replay
            buffer, and the update uses a minibatch sampled from that buffer. ``"slices"``:
            sequences for the recurrent Q-network (torchrl ``SliceSampler``).
        optimizer: ``"adam"`` (minibatch) or ``"rprop"`` (full batch: one step per epoch, the
            gradient accumulated over the whole training set in chunks; NFQ's original).
        lr: learning rate of the optimizer.
        gamma: discount factor (0.99 in the paper).
        loss_function: distance between prediction and target: ``"smooth_l1"`` (paper),
            ``"l2"`` or ``"l1"``.
        batch_size: tuples per gradient step (minibatch size; for ``"slices"`` the number of
            transitions per step including burn-in, split into slices of
            ``burn_in + seq_len``).
        epochs: length of training in epochs (pass-equivalents, see module docstring).
        iteration_epochs: NFQ only: epochs E fitted per iteration; the number of iterations is
            ``ceil(epochs / iteration_epochs)`` (the last one is shorter if E does not divide
            ``epochs``). Default 4: Riedmiller fits each iteration to convergence; 4 warm-started
            epochs are a compromise so that the ablation keeps DQN's epoch budget
            (20 epochs = 5 NFQ iterations). See docs/algorithms.md.
        reinit_each_iteration: NFQ only: re-initialise the network's weights at the start of
            every iteration (fitting Q_{k+1} from scratch) instead of warm-starting from Q_k.
        target_update_interval: gradient steps between two copies of the online network into
            the target network (``target="network"``).
        double_dqn: use the online network to pick argmax_a' and the target network to value
            it (van Hasselt et al. 2016). Only with ``target="network"``.
        replay_capacity: batch-DQN's replay buffer capacity (much smaller than the data).
        push_batch_size: batch-DQN: tuples drawn from the batch data per step and offered to
            the filter; ``None`` = ``batch_size``.
        learning_starts: batch-DQN: minimum number of tuples in the buffer before updates start;
            ``None`` = ``batch_size``. Steps before that only fill the buffer (they still count
            as steps).
        eps_start: batch-DQN: initial epsilon = probability of taking the *logged* action
            (1 - epsilon: the greedy action).
        eps_end: batch-DQN: final epsilon.
        eps_decay_fraction: batch-DQN: epsilon decays linearly from ``eps_start`` to
            ``eps_end`` over this fraction of all training steps, then stays at ``eps_end``.
        cql_alpha: weight of CQL's conservative term (``loss_qvalue + alpha * loss_cql``).
        max_grad_norm: clip the gradient norm to this value; ``None`` = no clipping.
        hidden: hidden layer sizes of the Q-network MLP (paper: 100, 25).
        activation: hidden activation: ``"relu"`` (paper), ``"tanh"`` or ``"elu"``.
        recurrent: use the recurrent Q-network (DRQN); requires ``sampling="slices"``.
        rnn_type: ``"gru"`` or ``"lstm"``.
        rnn_hidden: size of the recurrent state.
        seq_len: DRQN: steps per slice that carry a loss.
        burn_in: DRQN: steps at the start of each slice that only warm up the recurrent state
            (no loss, no gradient; R2D2-style).
        eval_every_steps: record the history (Bellman residual on train and held-out data,
            Q values) every this many steps; ``None`` = once per epoch.
        residual_max_samples: evaluate the train Bellman residual on at most this many tuples
            (a fixed, seeded subset); ``None`` = all of them.
        eval_chunk_size: rows per forward pass when evaluating over whole datasets.
        checkpoint_every_steps: write a checkpoint every this many steps (needs ``ckpt_dir``);
            one is also written at the end.
        resume: resume from ``ckpt_dir``'s checkpoint if it exists.
        logger: ``"csv"`` (default), ``"tensorboard"`` (needs the ``tensorboard`` package) or
            ``"none"``; only used when ``train`` is not given a logger.
        log_dir: where the logger writes; ``None`` = ``<ckpt_dir>/logs`` (no logging without
            a ``ckpt_dir``).
        progress: show a tqdm progress bar.
    """

    name: str = "batch_dqn"
    objective: str = "td"
    target: str = "network"
    sampling: str = "policy_filtered"
    optimizer: str = "adam"
    lr: float = 1e-3
    gamma: float = 0.99
    loss_function: str = "smooth_l1"
    batch_size: int = 256
    epochs: int = 20
    iteration_epochs: int = 4
    reinit_each_iteration: bool = False
    target_update_interval: int = 1000
    double_dqn: bool = False
    replay_capacity: int = 50_000
    push_batch_size: int | None = None
    learning_starts: int | None = None
    eps_start: float = 1.0
    eps_end: float = 0.1
    eps_decay_fraction: float = 0.5
    cql_alpha: float = 1.0
    max_grad_norm: float | None = None
    hidden: list[int] = field(default_factory=lambda: [100, 25])
    activation: str = "relu"
    recurrent: bool = False
    rnn_type: str = "gru"
    rnn_hidden: int = 64
    seq_len: int = 32
    burn_in: int = 8
    eval_every_steps: int | None = None
    residual_max_samples: int | None = None
    eval_chunk_size: int = 65_536
    checkpoint_every_steps: int = 1000
    resume: bool = True
    logger: str = "csv"
    log_dir: str | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field for any invalid or inconsistent setting."""
        _choice("objective", self.objective, OBJECTIVES)
        _choice("target", self.target, TARGETS)
        _choice("sampling", self.sampling, SAMPLINGS)
        _choice("optimizer", self.optimizer, OPTIMIZERS)
        _choice("loss_function", self.loss_function, LOSS_FUNCTIONS)
        _choice("logger", self.logger, LOGGERS)
        _choice("rnn_type", self.rnn_type, RNN_TYPES)
        for name in ("batch_size", "epochs", "iteration_epochs", "target_update_interval",
                     "replay_capacity", "rnn_hidden", "seq_len", "eval_chunk_size",
                     "checkpoint_every_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"AlgorithmConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.burn_in < 0:
            raise ValueError(f"AlgorithmConfig.burn_in must be >= 0, got {self.burn_in}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"AlgorithmConfig.gamma must be in [0, 1), got {self.gamma}")
        for name in ("eps_start", "eps_end", "eps_decay_fraction"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"AlgorithmConfig.{name} must be in [0, 1], got {v}")
        if self.lr <= 0:
            raise ValueError(f"AlgorithmConfig.lr must be > 0, got {self.lr}")
        if self.objective == "bc" and self.target != "none":
            raise ValueError("AlgorithmConfig: objective='bc' needs target='none' (BC does not bootstrap)")
        if self.objective != "bc" and self.target == "none":
            raise ValueError(f"AlgorithmConfig: objective={self.objective!r} needs a target ('network' or 'iteration')")
        if self.target == "iteration":
            if self.objective != "td":
                raise ValueError("AlgorithmConfig: target='iteration' (NFQ) only supports objective='td'")
            if self.double_dqn:
                raise ValueError("AlgorithmConfig: double_dqn has no effect with target='iteration' "
                                 "(Q_k and the fitted network coincide when the targets are computed)")
            if self.sampling in ("policy_filtered", "slices"):
                raise ValueError("AlgorithmConfig: target='iteration' (NFQ) samples the batch itself: "
                                 "use sampling='epoch' or 'uniform'")
        if self.double_dqn and self.target != "network":
            raise ValueError("AlgorithmConfig: double_dqn needs target='network'")
        if self.optimizer == "rprop" and self.target != "iteration":
            raise ValueError("AlgorithmConfig: optimizer='rprop' (full batch) is NFQ's optimizer: "
                             "it needs target='iteration'")
        if self.recurrent != (self.sampling == "slices"):
            raise ValueError("AlgorithmConfig: recurrent=True and sampling='slices' go together")
        if self.recurrent and self.objective != "td":
            raise ValueError("AlgorithmConfig: the recurrent Q-network supports objective='td' only")
        if self.sampling == "slices" and self.batch_size < self.burn_in + self.seq_len:
            raise ValueError("AlgorithmConfig: batch_size must hold at least one slice "
                             f"(burn_in + seq_len = {self.burn_in + self.seq_len})")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of all fields (for logging and checkpoint identity)."""
        return asdict(self)


@dataclass
class PolicyConfig:
    """How the two agents of a dyad share (or do not share) a Q-network.

    Attributes:
        kind: ``"symmetric"``: one network for every agent (the paper's setting: roles are
            swapped to double the data). ``"asymmetric"``: one network per group, the group
            being the id under ``group_key``; torchrl's ``MultiAgentMLP(share_params=False)``
            in spirit, but each tuple is routed to its own group's network only.
        group_key: the id key asymmetric policies route on: ``"role"`` (e.g. F/M in IEMOCAP),
            ``"speaker"`` (one network per person: cannot act for speakers absent from
            training) or ``"agent"`` (position in the dialog).
        n_groups: number of groups; ``None`` = ``max(id) + 1`` over the training data.
    """

    kind: str = "symmetric"
    group_key: str = "role"
    n_groups: int | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field for an invalid setting."""
        _choice("kind", self.kind, POLICY_KINDS, owner="PolicyConfig")
        _choice("group_key", self.group_key, GROUP_KEYS, owner="PolicyConfig")
        if self.n_groups is not None and self.n_groups < 1:
            raise ValueError(f"PolicyConfig.n_groups must be >= 1 or None, got {self.n_groups}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of all fields."""
        return asdict(self)


def _choice(name: str, value: str, allowed: tuple[str, ...], owner: str = "AlgorithmConfig") -> None:
    if value not in allowed:
        raise ValueError(f"{owner}.{name} must be one of {allowed}, got {value!r}")
