"""Configuration of the MDP stage: tuples, dataset cache, folds, the two-agent env, collection."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from dyad.mdp.schema import VIEW_GROUP_KEYS


@dataclass
class MdpConfig:
    """How recorded (or simulated) dyads become ``<s, a, r, s'>`` tuples.

    Every field has a YAML twin in ``conf/mdp/default.yaml`` with the same name.

    Attributes:
        own_action_state: append the agent's own recent actions to the state: ``observation``
            (and the next observation) become the partner's features followed by ``A + 1``
            own-action columns, in the dataset and in the env alike, so learners see them
            unchanged; the columns are also stored under ``own_action_state`` (see
            :mod:`dyad.mdp.schema`). Off by default, which is paper-faithful: the paper's
            agents did not know they were already laughing. When on, the state carries a
            one-hot of the agent's previous action and the time it has spent in its current
            non-"none" action.
        own_action_max_run_s: the run-length feature of ``own_action_state`` is
            ``min(run_seconds, own_action_max_run_s) / own_action_max_run_s`` so it lies in
            [0, 1]; longer runs saturate.
        allow_agents_without_events: a speaker with no events at all (no laugh, smile, nod,
            gaze...) and no turns has no annotation, which usually means it is missing, so by
            default building tuples for it is an error naming the dialog. Set true to accept
            such agents (their actions are then all "none"). A speaker with turns but no
            events is accepted and reported (``provenance["agents_without_events"]``): it
            simply never backchannels, like an IEMOCAP speaker who never laughs.
        cache_dir: directory under which datasets are stored, one sub-directory per config
            hash. Relative paths are relative to the working directory.
        n_folds: number of leave-one-session-out folds. With exactly ``n_folds`` sessions each
            fold holds out one session; with more, the sorted sessions are split into
            ``n_folds`` contiguous groups (``dyad.mdp.folds.fold_sessions``).
        normalize: fit a per-feature standardisation on the training part of each fold (never
            on the test part) and expose it with the fold.
        normalize_eps: floor on the standard deviation used by that standardisation, so
            constant features do not divide by zero.
        view: which per-agent learning view the experiment uses: ``"pooled"`` (one symmetric
            policy for both speakers), ``"role"`` (one policy per role, e.g. female/male in
            IEMOCAP) or ``"speaker"`` (one policy per speaker id). The groups are the ids in
            the view's column (``dyad.mdp.schema.VIEW_GROUP_KEYS``: ``role`` / ``speaker``),
            the same column an asymmetric policy routes on, so with ``"role"`` or
            ``"speaker"`` the policy must be ``kind=asymmetric`` with
            ``group_key=<view>`` (``dyad.mdp.collect_fold`` checks it).
        view_key: train (and evaluate) only one group of ``view``: a role name (e.g.
            ``"F"``: only the female-role agents' tuples) or a speaker id. ``null`` (the
            default) keeps every group. Needs ``view`` = ``"role"`` or ``"speaker"``; the
            fold's normalisation is then fitted on that group's training rows only.
        env_mode: mode of ``dyad/Backchannel-v0``: ``"replay"`` steps through recorded
            dialogs (partners do not react); ``"simulated"`` drives the simulator's
            interactive partner so actions change what happens next.
        env_max_steps: optional cap on the steps of one env episode (``None``: the whole
            dialog). Hitting it is truncation, like the end of a recording.
        collector_frames_per_batch: number of tuples per batch yielded by the offline
            collector (both agents counted).
        build_chunk_frames: dataset rows written per chunk while building; bounds the
            builder's working memory independently of the corpus size.
        orphan_max_age_h: a build removes ``.tmp-*`` / ``.stale-*`` directories in the dataset
            cache that have not changed for this many hours: leftovers of builds killed
            before they could clean up (a live build never leaves its directory unchanged
            that long). ``null`` keeps them.
    """

    own_action_state: bool = False
    own_action_max_run_s: float = 10.0
    allow_agents_without_events: bool = False
    cache_dir: str = ".cache/dyad/mdp"
    n_folds: int = 5
    normalize: bool = True
    normalize_eps: float = 1e-6
    view: str = "pooled"
    view_key: str | None = None
    env_mode: str = "replay"
    env_max_steps: int | None = None
    collector_frames_per_batch: int = 65536
    build_chunk_frames: int = 262144
    orphan_max_age_h: float | None = 6.0

    def __post_init__(self) -> None:
        if self.own_action_max_run_s <= 0:
            raise ValueError(f"mdp.own_action_max_run_s must be > 0, got {self.own_action_max_run_s}")
        if self.n_folds < 2:
            raise ValueError(f"mdp.n_folds must be >= 2, got {self.n_folds}")
        if self.view not in VIEW_KINDS:
            raise ValueError(f"mdp.view must be one of {VIEW_KINDS}, got {self.view!r}")
        if self.view_key is not None and self.view == "pooled":
            raise ValueError(f"mdp.view_key={self.view_key!r} selects one group of a view: set mdp.view to 'role' "
                             "or 'speaker' (the pooled view has a single group)")
        if self.env_mode not in ENV_MODES:
            raise ValueError(f"mdp.env_mode must be one of {ENV_MODES}, got {self.env_mode!r}")
        if self.env_max_steps is not None and self.env_max_steps < 1:
            raise ValueError(f"mdp.env_max_steps must be >= 1 or null, got {self.env_max_steps}")
        if self.orphan_max_age_h is not None and self.orphan_max_age_h <= 0:
            raise ValueError(f"mdp.orphan_max_age_h must be > 0 or null, got {self.orphan_max_age_h}")
        if self.collector_frames_per_batch < 1 or self.build_chunk_frames < 1:
            raise ValueError("mdp.collector_frames_per_batch and mdp.build_chunk_frames must be >= 1")


VIEW_KINDS = tuple(VIEW_GROUP_KEYS)  # ("pooled", "role", "speaker")
ENV_MODES = ("replay", "simulated")

#: Fields that change the tuples themselves (and so the dataset hash). The others (cache
#: location, fold count, env and collector settings) do not change a stored dataset.
DATASET_FIELDS = ("own_action_state", "own_action_max_run_s", "allow_agents_without_events")


def check_policy_view(view: str, view_key: Any, policy: Any) -> None:
    """Check that a policy's groups are the view's groups (one definition of role / speaker).

    With ``view`` = ``"role"`` or ``"speaker"`` the learner must route each row on that
    view's column (``schema.VIEW_GROUP_KEYS[view]``): ``policy.kind="asymmetric"`` and
    ``policy.group_key=view``. With ``view_key`` set (a single group) a symmetric policy is
    also accepted: one group needs one network either way. The pooled view accepts any
    policy (an asymmetric one on pooled data routes on its own ``group_key``, whose ids are
    the same columns). ``policy`` is duck-typed (``kind``, ``group_key``), e.g.
    ``algorithms.PolicyConfig``.

    Light (no torch import), so a config can be checked before any work.

    Raises:
        ValueError: naming both settings and the fix.

    Examples:
        >>> from types import SimpleNamespace as P
        >>> check_policy_view("role", None, P(kind="asymmetric", group_key="role"))
        >>> check_policy_view("role", None, P(kind="symmetric", group_key="role"))
        Traceback (most recent call last):
        ...
        ValueError: mdp.view='role' learns one policy per role: set policy.kind=asymmetric and policy.group_key=role (got policy.kind='symmetric', policy.group_key='role'), or mdp.view=pooled
    """
    if view not in VIEW_GROUP_KEYS:
        raise ValueError(f"mdp.view must be one of {tuple(VIEW_GROUP_KEYS)}, got {view!r}")
    column = VIEW_GROUP_KEYS[view]
    if column is None or policy is None:
        return
    if isinstance(policy, Mapping):
        kind, key = policy.get("kind"), policy.get("group_key")
    else:
        kind, key = getattr(policy, "kind", None), getattr(policy, "group_key", None)
    if kind == "asymmetric" and key == column:
        return
    if kind == "symmetric" and view_key is not None:
        return
    raise ValueError(
        f"mdp.view={view!r} learns one policy per {view}: set policy.kind=asymmetric and policy.group_key={column} "
        f"(got policy.kind={kind!r}, policy.group_key={key!r}), or mdp.view=pooled"
    )
