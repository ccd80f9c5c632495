"""Atomic training checkpoints, and the trained model file a user deploys.

A *checkpoint* (:func:`save_checkpoint`) holds everything the next training step depends on:
networks (online and target, inside the loss module's state), optimizer, batch-DQN's replay
buffer, NFQ's frozen targets, the sampler's permutation, every RNG state, the step counter and
the history so far.

A *model file* (:func:`save_qfunction`) holds what inference needs and nothing else: the
Q-network's weights and what rebuilds it, **the training fold's feature standardisation**, the
feature config (with its hash and the column names), the action names and the MDP options that
shape the observation (the own-action state). :func:`load_qfunction` returns a
:class:`TrainedQFunction`, whose ``q_values`` takes *raw* observations (the features as
``dyad.features`` computes them) and applies the saved standardisation itself, so a model can
never be run on unstandardised inputs by mistake. ``algorithms.listener.Listener`` builds on it
to run a model on a live microphone stream.

Both are written to a temporary file in the same directory and moved into place with
``os.replace`` (``dyad.atomic``), so a run killed while writing leaves the previous file intact.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import asdict
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn

from dyad.atomic import atomic_write
from dyad.mdp import schema

CHECKPOINT_NAME = "checkpoint.pt"
#: Model files written by :func:`save_qfunction` carry this ``format``; files without the key
#: are the first format (weights and network config only: no normaliser, no feature config).
QFUNCTION_FORMAT = 2
#: What the experiment pipeline names each fold's model file (``checkpoints/<algo>/fold_<k>/``).
MODEL_NAME = "model.pt"


def checkpoint_path(ckpt_dir: str | os.PathLike) -> Path:
    """Where :func:`save_checkpoint` writes in ``ckpt_dir``."""
    return Path(ckpt_dir) / CHECKPOINT_NAME


def save_checkpoint(ckpt_dir: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` atomically to ``<ckpt_dir>/checkpoint.pt`` and return the path.

    Examples:
        >>> save_checkpoint(tmp_path, {"step": 3})                       # doctest: +SKIP
    """
    return atomic_write(checkpoint_path(ckpt_dir), lambda f: torch.save(state, f))


def load_checkpoint(ckpt_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The checkpoint in ``ckpt_dir``, or ``None`` if there is none.

    Raises:
        RuntimeError: naming the file, if it exists but cannot be read.
    """
    path = checkpoint_path(ckpt_dir)
    if not path.exists():
        return None
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # a corrupt file must not be silently ignored
        raise RuntimeError(f"{path}: unreadable checkpoint ({err}); delete it to start over") from err


def save_qfunction(path: str | os.PathLike, result, *, normalizer: Any = None, feature_config: Any = None,
                   action_names: Sequence[str] | None = None, feature_names: Sequence[str] | None = None,
                   mdp_config: Any = None) -> Path:
    """Save a trained Q-function with everything inference needs, atomically, to ``path``.

    The file holds the weights and the network config, and with them the training fold's
    standardisation, the feature config (its fields, :func:`dyad.features.config_hash`, the
    column names and the library versions that computed the features), the action names and
    the own-action option of the MDP. :func:`load_qfunction` gives it back as a
    :class:`TrainedQFunction` that maps raw observations to Q-values.

    Args:
        path: target file (by convention ``checkpoints/<algo>/fold_<k>/model.pt``).
        result: a :class:`~algorithms.train.TrainResult`.
        normalizer: the ``dyad.features.Standardizer`` (or its ``state_dict()``) fitted on the
            training fold, the one the training observations were standardised with; ``None``
            if the model was trained on raw observations (``mdp.normalize: false``). The file
            records which, so a model trained on standardised inputs is never run without it.
        feature_config: the ``dyad.features.FeatureConfig`` (or a mapping of its fields) the
            observations were computed with; needed to run the model on audio
            (``Listener``). ``None``: the file cannot be deployed on audio.
        action_names: the action space's names, in action-id order (``len == n_actions``).
        feature_names: optional check: the observation column names as the dataset stores
            them (``DyadDataset.feature_names``) or the partner-feature names only; they must
            equal ``dyad.features.feature_names(feature_config)`` (+ the own-action names).
        mdp_config: the ``MdpConfig`` (or mapping) of the dataset; its ``own_action_state`` and
            ``own_action_max_run_s`` are saved (a model whose observation carries own-action
            columns needs them at inference).

    Returns:
        ``path``.

    Raises:
        ValueError: the pieces do not describe the network's input (column count, action
            count, names), naming what differs.

    Examples:
        >>> save_qfunction("runs/fold0/model.pt", result, normalizer=fold.normalizer,
        ...                feature_config=rc.features, action_names=["none", "laugh"])  # doctest: +SKIP
        >>> qf = load_qfunction("runs/fold0/model.pt")                       # doctest: +SKIP
        >>> qf.q_values(raw_td)        # standardised with the saved fold statistics # doctest: +SKIP
    """
    qf = result.qnet
    in_features = _in_features(qf.net)
    where = f"save_qfunction({path})"
    norm_state = None
    if normalizer is not None:
        from dyad.features import Standardizer

        std = normalizer if isinstance(normalizer, Standardizer) else Standardizer.from_state_dict(normalizer)
        norm_state = std.state_dict()
        if len(norm_state["mean"]) != in_features:
            raise ValueError(f"{where}: the normalizer has {len(norm_state['mean'])} dims, the network takes "
                             f"{in_features} observation columns")
    if action_names is not None:
        action_names = [str(a) for a in action_names]
        if len(action_names) != qf.n_actions:
            raise ValueError(f"{where}: {len(action_names)} action names {action_names} for a network with "
                             f"{qf.n_actions} actions")
    own = None
    if mdp_config is not None:
        from dyad.mdp.config import MdpConfig

        get = mdp_config.get if isinstance(mdp_config, Mapping) else (lambda k, d: getattr(mdp_config, k, d))
        own = {"enabled": bool(get("own_action_state", MdpConfig.own_action_state)),
               "max_run_s": float(get("own_action_max_run_s", MdpConfig.own_action_max_run_s))}
    own_state = bool(own and own["enabled"])
    features = None
    observation_names = None
    if feature_config is not None:
        from dyad.features import FeatureConfig, config_hash
        from dyad.features import feature_names as names_of
        from dyad.features.cache import library_versions

        fcfg = FeatureConfig.coerce(feature_config)
        partner = names_of(fcfg)
        observation_names = list(partner)
        if own_state:
            if action_names is None:
                raise ValueError(f"{where}: mdp_config.own_action_state is on: pass action_names (they name "
                                 "the own-action columns)")
            from dyad.mdp.tuples import own_action_names

            observation_names += own_action_names(action_names)
        if feature_names is not None and list(feature_names) not in (partner, observation_names):
            given = list(feature_names)
            raise ValueError(f"{where}: feature_names differ from the feature config's: {_first_difference(given, observation_names)}")
        if len(observation_names) != in_features:
            hint = (" (the observation carries own-action columns? pass mdp_config)"
                    if in_features == len(partner) + qf.n_actions + 1 and not own_state else "")
            raise ValueError(f"{where}: the feature config gives {len(observation_names)} observation columns, "
                             f"the network takes {in_features}{hint}")
        features = {"config": asdict(fcfg), "config_hash": config_hash(fcfg), "names": partner,
                    "library_versions": library_versions(fcfg)}
    import dyad

    state = {"format": QFUNCTION_FORMAT, "config": result.config.to_dict(), "policy": result.policy.to_dict(),
             "in_features": in_features, "n_actions": qf.n_actions, "group_key": qf.group_key,
             "state_dict": qf.net.state_dict(), "normalizer": norm_state, "features": features,
             "observation_names": observation_names, "action_names": action_names, "own_action": own,
             "dyad_version": getattr(dyad, "__version__", "unknown")}
    return atomic_write(path, lambda f: torch.save(state, f))


def load_qfunction(path: str | os.PathLike, *, normalizer: Any = None) -> "TrainedQFunction":
    """The model saved by :func:`save_qfunction`, as a :class:`TrainedQFunction`.

    Its ``q_values(td)`` takes **raw** observations and applies the saved training-fold
    standardisation. A file without a normaliser loads with a warning that says so: either it
    was saved with ``normalizer=None`` (a model trained on raw observations) or it is a
    first-format file (from before normalisers were bundled), for which the fold's
    ``normalizer.json`` can be given here.

    Args:
        path: the model file.
        normalizer: only for a first-format file: the standardisation it was trained with (a
            ``Standardizer``, its state dict, or the path of the fold's ``normalizer.json``).
            For a file that records its own (or records that it had none) this must be
            ``None`` or the same statistics.

    Raises:
        RuntimeError: the file cannot be read (naming it).
        ValueError: ``normalizer`` contradicts what the file records.

    Examples:
        >>> qf = load_qfunction("runs/fold0/model.pt")                       # doctest: +SKIP
        >>> qf.greedy_actions(extract_features(samples))                     # doctest: +SKIP
    """
    from algorithms.config import AlgorithmConfig
    from algorithms.networks import QFunction
    from algorithms.train import build_qnetwork
    from dyad.features import Standardizer

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise RuntimeError(f"{path}: unreadable Q-function file ({err})") from err
    fmt = int(state.get("format", 1))
    if fmt > QFUNCTION_FORMAT:
        raise RuntimeError(f"{path}: model file format {fmt} is newer than this dyad reads ({QFUNCTION_FORMAT})")
    cfg = AlgorithmConfig(**state["config"])
    net = build_qnetwork(cfg, state["in_features"], state["n_actions"], state["policy"]["n_groups"])
    net.load_state_dict(state["state_dict"])
    inner = QFunction(net, state["group_key"], state["n_actions"], chunk_size=cfg.eval_chunk_size)

    given = _as_standardizer(normalizer, path) if normalizer is not None else None
    saved = state.get("normalizer") if fmt >= 2 else None
    if fmt >= 2 and given is not None:
        if saved is None:
            raise ValueError(f"{path}: the file records that the model was trained on raw observations "
                             "(saved with normalizer=None); a normalizer cannot be added to it")
        if given.state_dict() != Standardizer.from_state_dict(saved).state_dict():
            raise ValueError(f"{path}: the normalizer given differs from the one saved with the model "
                             "(the saved one is used; pass normalizer=None)")
    norm = Standardizer.from_state_dict(saved) if saved is not None else given
    if norm is not None and len(norm.mean) != state["in_features"]:
        raise ValueError(f"{path}: the normalizer has {len(norm.mean)} dims, the network takes "
                         f"{state['in_features']} observation columns")
    if norm is None:
        if fmt < 2:
            warnings.warn(f"{path}: first-format model file: no feature standardisation was saved with it, so "
                          "q_values applies none; if it was trained on standardised observations (mdp.normalize: "
                          "true, the default) pass the fold's normalizer.json: load_qfunction(path, "
                          "normalizer=...)", UserWarning, stacklevel=2)
        else:
            warnings.warn(f"{path}: saved without a normalizer (trained on raw observations): q_values "
                          "applies no standardisation", UserWarning, stacklevel=2)
    return TrainedQFunction(inner, normalizer=norm, features=state.get("features"),
                            observation_names=state.get("observation_names"),
                            action_names=state.get("action_names"), own_action=state.get("own_action"),
                            path=Path(path), format=fmt,
                            metadata={"config": state["config"], "policy": state["policy"],
                                      "dyad_version": state.get("dyad_version")})


class TrainedQFunction(nn.Module):
    """A trained Q-function bundled with the input pipeline it was trained with.

    Every entry point takes **raw** observations (``dyad.features`` rows, followed by the
    own-action columns if the model uses them) and standardises them with the saved
    training-fold statistics before the network sees them. The plain Q-function over
    standardised inputs is :attr:`qfunction`.

    Attributes:
        qfunction: the :class:`~algorithms.networks.QFunction` over *standardised* inputs.
        normalizer: the training fold's ``dyad.features.Standardizer`` (``None``: the model
            takes raw observations as they are).
        feature_config: the ``dyad.features.FeatureConfig`` of the observations (``None`` in a
            file saved without it).
        feature_config_hash / feature_names / library_versions: as saved (``None`` without a
            feature config); ``feature_names`` are the partner-feature columns.
        observation_names: every observation column (features, then own-action columns).
        action_names: the actions, in id order (``None`` if not saved).
        own_action_state / own_action_max_run_s: the MDP's own-action option.
        path: the file it was loaded from; format: its format number.

    Examples:
        >>> qf = load_qfunction("checkpoints/batch_dqn/fold_0/model.pt")     # doctest: +SKIP
        >>> qf.q_values(fold.test)          # raw dataset rows in, Q-values out  # doctest: +SKIP
    """

    def __init__(self, qfunction: Any, *, normalizer: Any = None, features: Mapping[str, Any] | None = None,
                 observation_names: Sequence[str] | None = None, action_names: Sequence[str] | None = None,
                 own_action: Mapping[str, Any] | None = None, path: Path | None = None, format: int = QFUNCTION_FORMAT,
                 metadata: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.qfunction = qfunction
        self.normalizer = normalizer
        self.features = dict(features) if features else None
        self.feature_config = None
        if self.features is not None:
            from dyad.features import FeatureConfig

            try:
                self.feature_config = FeatureConfig.from_dict(self.features["config"])
            except (TypeError, ValueError) as err:
                raise ValueError(f"{path}: the saved feature config is not valid for this dyad version ({err})") from err
        self.observation_names = list(observation_names) if observation_names is not None else None
        self.action_names = list(action_names) if action_names is not None else None
        own = dict(own_action or {})
        self.own_action_state = bool(own.get("enabled", False))
        self.own_action_max_run_s = float(own["max_run_s"]) if "max_run_s" in own else None
        self.mdp_recorded = own_action is not None
        self.path = path
        self.format = format
        self.metadata = dict(metadata or {})
        # the standardisation as float32 tensors, computed once (same arithmetic as
        # ``Standardizer.transform`` on a float32 tensor, which training used)
        self._loc = self._scale = None
        if normalizer is not None:
            self._loc = torch.as_tensor(normalizer.mean, dtype=torch.float32)
            self._scale = torch.as_tensor(normalizer.scale, dtype=torch.float32)

    # ---- what the file says ------------------------------------------------------------------
    @property
    def feature_config_hash(self) -> str | None:
        return self.features["config_hash"] if self.features else None

    @property
    def feature_names(self) -> list[str] | None:
        return list(self.features["names"]) if self.features else None

    @property
    def library_versions(self) -> dict[str, str] | None:
        return dict(self.features.get("library_versions", {})) if self.features else None

    @property
    def normalized(self) -> bool:
        """Whether inference standardises its inputs (a normaliser was saved or given)."""
        return self.normalizer is not None

    @property
    def net(self) -> nn.Module:
        return self.qfunction.net

    @property
    def recurrent(self) -> bool:
        return self.qfunction.recurrent

    @property
    def group_key(self) -> str | None:
        return self.qfunction.group_key

    @property
    def n_actions(self) -> int:
        return self.qfunction.n_actions

    @property
    def in_features(self) -> int:
        return _in_features(self.qfunction.net)

    def __repr__(self) -> str:
        norm = "standardises raw inputs with the saved training-fold normaliser" if self.normalized else \
            "NO normaliser: takes observations as they are"
        return (f"TrainedQFunction({self.path}, in={self.in_features}, actions={self.action_names or self.n_actions}, "
                f"group_key={self.group_key}, recurrent={self.recurrent}, own_action_state={self.own_action_state}; {norm})")

    # ---- inference on raw observations -------------------------------------------------------
    def standardise(self, observation: Any) -> torch.Tensor:
        """Raw observations ``[..., F]`` -> the network's float32 input (identity without a normaliser)."""
        x = torch.as_tensor(observation, dtype=torch.float32)
        if x.shape[-1] != self.in_features:
            raise ValueError(f"{self.path}: observations have {x.shape[-1]} columns, the model takes "
                             f"{self.in_features}" + (f" ({self._columns_hint()})" if self.observation_names else ""))
        if self._loc is None:
            return x
        return (x - self._loc) / self._scale

    def _columns_hint(self) -> str:
        n_feat = len(self.feature_names or [])
        if self.own_action_state:
            return f"{n_feat} features + {self.in_features - n_feat} own-action columns"
        return f"{n_feat} features"

    def standardised_td(self, td: TensorDictBase) -> TensorDictBase:
        """A new tensordict with what the network reads: the standardised observations (and next
        observations), the group id and, for a recurrent network, ``episode``/``frame``.

        A new one rather than a modified copy, so that nothing can be written back into ``td``
        (which may be a memmapped dataset)."""
        from tensordict import TensorDict

        keys = set(td.keys(True))
        out = TensorDict({schema.OBSERVATION: self.standardise(td.get(schema.OBSERVATION))}, batch_size=td.batch_size)
        if schema.NEXT_OBSERVATION in keys:
            out.set(schema.NEXT_OBSERVATION, self.standardise(td.get(schema.NEXT_OBSERVATION)))
        for key in (self.group_key, schema.EPISODE, schema.FRAME):
            if key is not None and key in keys:
                out.set(key, td.get(key))
        return out

    def q_values(self, td: TensorDictBase, *, next_state: bool = False) -> torch.Tensor:
        """Q(s, .) [N, A] for the raw observations of ``td`` (see ``QFunction.q_values``)."""
        return self.qfunction.q_values(self.standardised_td(td), next_state=next_state)

    def q_and_next(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``(Q(s, .), Q(s', .))`` for the raw observations of ``td``."""
        return self.qfunction.q_and_next(self.standardised_td(td))

    def forward(self, td: TensorDictBase) -> torch.Tensor:
        return self.q_values(td)

    @torch.no_grad()
    def q_from_observations(self, observation: Any, group: Any = None) -> torch.Tensor:
        """Q-values [N, A] of raw observation rows ``[N, F]`` (numpy or torch) of a feed-forward model.

        Args:
            observation: raw rows.
            group: for an asymmetric policy, the group id (an int for every row, or [N]).
        """
        if self.recurrent:
            raise ValueError(f"{self.path}: a recurrent Q-function needs sequences: use q_values(td) with "
                             "episode/frame, or algorithms.listener.Listener for a stream")
        from tensordict import TensorDict

        x = torch.as_tensor(observation, dtype=torch.float32)
        td = TensorDict({schema.OBSERVATION: x}, batch_size=[x.shape[0]])
        if self.group_key is not None:
            if group is None:
                raise ValueError(f"{self.path}: this asymmetric model routes on {self.group_key!r}: pass group=")
            td.set(self.group_key, torch.as_tensor(group, dtype=torch.long).expand(x.shape[0]).clone())
        return self.q_values(td)

    def greedy_actions(self, observation: Any, group: Any = None) -> torch.Tensor:
        """The greedy action [N] (int64) of raw observation rows."""
        return self.q_from_observations(observation, group).argmax(-1)


def _as_standardizer(normalizer: Any, path: Any):
    from dyad.features import Standardizer

    if isinstance(normalizer, Standardizer):
        return normalizer
    if isinstance(normalizer, (str, os.PathLike)):
        try:
            return Standardizer.from_state_dict(json.loads(Path(normalizer).read_text()))
        except (OSError, ValueError, KeyError) as err:
            raise ValueError(f"{path}: cannot read the normalizer {normalizer} ({err})") from err
    if isinstance(normalizer, Mapping):
        return Standardizer.from_state_dict(normalizer)
    raise TypeError(f"normalizer must be a Standardizer, its state dict or a normalizer.json path, "
                    f"got {type(normalizer).__name__}")


def _first_difference(given: Sequence[str], expected: Sequence[str]) -> str:
    for i, (a, b) in enumerate(zip(given, expected)):
        if a != b:
            return f"column {i} is {a!r}, expected {b!r}"
    return f"{len(given)} names, expected {len(expected)}"


def _in_features(net) -> int:
    base = net.nets[0]
    first = base.rnn if hasattr(base, "rnn") else base[0]
    return int(first.input_size if hasattr(first, "input_size") else first.in_features)
