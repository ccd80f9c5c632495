"""A trained listener on a live audio stream: audio chunks in, backchannel actions out.

:class:`Listener` is what goes on a robot. It is built from one model file
(:func:`algorithms.checkpoint.save_qfunction`, e.g. the pipeline's
``checkpoints/<algo>/fold_<k>/model.pt``) and runs, for every 25 ms frame of the partner's
voice, exactly the chain the model was trained on:

1. ``dyad.features.StreamingExtractor`` with the **saved** feature config (the same rows as the
   batch features of the dataset; refused if this dyad's features differ from the saved ones);
2. the own-action columns, if the model was trained with ``mdp.own_action_state`` (rebuilt from
   the listener's own decisions, as ``dyad.mdp.tuples.own_action_features`` does);
3. the **saved** training-fold standardisation;
4. the greedy action of the Q-network (a recurrent Q-network carries its hidden state from
   frame to frame).

Timing follows the MDP: the decision on the row stamped at the end of frame t is meant to be
executed during frame t + 1 (a robot cannot act inside the frame it is still hearing).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import asdict
from typing import Any

import numpy as np
import torch

from algorithms.checkpoint import TrainedQFunction, load_qfunction

#: Feature-config fields that do not change the numbers (see ``dyad.features.config_hash``).
_NUMERICALLY_IRRELEVANT = ("block_frames", "allow_noncausal")


class Listener:
    """Streaming greedy policy of a saved model: ``push(audio) -> actions`` of the new frames.

    Args:
        model: a model file path or a :class:`~algorithms.checkpoint.TrainedQFunction`.
        group: for an asymmetric policy, the group id the robot acts as (e.g. its role id in
            the training dataset); must be a group the model was trained for.
        feature_config: only needed for a file saved without one (refused otherwise unless it
            equals the saved config in every field that changes the numbers).
        normalizer: only for a first-format file (see :func:`load_qfunction`).

    Raises:
        ValueError: naming the file and what differs, if the model cannot be run on this
            dyad's streaming features: no feature config, a config or feature names that
            differ from the extractor's, a column count that does not match, a first-format
            file without a normaliser, or a missing/untrained ``group``.

    Attributes:
        model: the :class:`TrainedQFunction`.
        extractor: the ``StreamingExtractor`` (saved config).
        action_names: the actions, in id order.
        last_q_values: ``(k, A)`` float32 Q-values of the rows of the last push.
        last_observations: ``(k, F)`` raw observations (features + own-action columns) of the
            rows of the last push, before standardisation.

    Examples:
        >>> listener = Listener("checkpoints/batch_dqn/fold_0/model.pt")    # doctest: +SKIP
        >>> for chunk in microphone_chunks_16k():                           # doctest: +SKIP
        ...     for a in listener.push(chunk):
        ...         robot.act(listener.action_names[a])
    """

    def __init__(self, model: TrainedQFunction | str | os.PathLike, *, group: int | None = None,
                 feature_config: Any = None, normalizer: Any = None) -> None:
        from dyad.features import FeatureConfig, StreamingExtractor, config_hash, feature_names

        if not isinstance(model, TrainedQFunction):
            model = load_qfunction(model, normalizer=normalizer)
        elif normalizer is not None:
            raise ValueError("Listener: normalizer= is for a model file path; this model is already loaded")
        self.model = model
        where = str(model.path) if model.path is not None else "Listener(model)"
        # ---- the feature pipeline must be the one the model was trained on -------------------
        saved_cfg = model.feature_config
        if saved_cfg is None:
            if feature_config is None:
                raise ValueError(f"{where}: the model file carries no feature config, so the features it was "
                                 "trained on are unknown; re-save it with save_qfunction(..., feature_config=...) "
                                 "or pass Listener(..., feature_config=) the config its dataset was built with")
            cfg = FeatureConfig.coerce(feature_config)
        else:
            cfg = saved_cfg
            if feature_config is not None:
                diff = _config_differences(saved_cfg, FeatureConfig.coerce(feature_config))
                if diff:
                    raise ValueError(f"{where}: the model was trained on features with a different config: {diff}")
            if model.feature_config_hash != config_hash(saved_cfg):
                raise ValueError(
                    f"{where}: the feature definition changed since the model was saved (its config hash is "
                    f"{model.feature_config_hash}, this dyad computes {config_hash(saved_cfg)} for the same "
                    "fields: FEATURES_VERSION was bumped); retrain on the current features")
            names_now = feature_names(saved_cfg)
            if model.feature_names != names_now:
                raise ValueError(f"{where}: the saved feature names differ from the extractor's: "
                                 f"{_name_difference(model.feature_names, names_now)}")
            from dyad.features.cache import library_versions

            libs_now = library_versions(saved_cfg)
            if model.library_versions and model.library_versions != libs_now:
                warnings.warn(f"{where}: the features were computed with {model.library_versions} for training, "
                              f"now with {libs_now}; the numbers may differ slightly", UserWarning, stacklevel=2)
        try:
            self.extractor = StreamingExtractor(cfg)
        except ValueError as err:  # e.g. a non-causal pitch backend, which cannot stream
            raise ValueError(f"{where}: the model's features cannot be computed on a stream: {err}") from err
        self.feature_config = cfg
        n_feat = self.extractor.n_features
        # ---- the observation: features (+ own-action columns) -----------------------------------
        self.n_actions = model.n_actions
        self.action_names = model.action_names or [str(a) for a in range(self.n_actions)]
        self.own_dim = self.n_actions + 1 if model.own_action_state else 0
        if model.own_action_state and model.own_action_max_run_s is None:
            raise ValueError(f"{where}: own_action_state is on but own_action_max_run_s was not saved")
        if n_feat + self.own_dim != model.in_features:
            extra = model.in_features - n_feat
            hint = (f"; {extra} = n_actions + 1 extra columns look like an own-action state, but the file does "
                    "not record mdp.own_action_state (re-save with save_qfunction(..., mdp_config=...))"
                    if extra == self.n_actions + 1 and not model.own_action_state else "")
            raise ValueError(f"{where}: the model takes {model.in_features} observation columns, the extractor "
                             f"gives {n_feat} features" + (f" + {self.own_dim} own-action columns" if self.own_dim else "")
                             + hint)
        if model.format < 2 and not model.normalized:
            raise ValueError(f"{where}: first-format model file without its normaliser: pass "
                             "Listener(path, normalizer=<the fold's normalizer.json>) so the features are "
                             "standardised as in training")
        # ---- routing -----------------------------------------------------------------------------
        self.group = None
        if model.group_key is not None:
            trained = model.net.trained_groups.nonzero().reshape(-1).tolist()
            if group is None:
                raise ValueError(f"{where}: this asymmetric model has one network per {model.group_key!r}: pass "
                                 f"Listener(..., group=<id>) with one of the trained ids {trained}")
            if int(group) not in trained:
                raise ValueError(f"{where}: no trained network for {model.group_key} {group}; trained ids: {trained}")
            self.group = torch.tensor([int(group)], dtype=torch.long)
        elif group is not None:
            raise ValueError(f"{where}: group={group} given, but the model is symmetric (one network for every agent)")
        self.hop_s = cfg.hop_s
        self.reset()

    # ---- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new conversation: empty audio history, no previous action, zero hidden state."""
        self.extractor.reset()
        self._hidden = None
        self._last_action = 0      # "none" before the first frame, as in the dataset
        self._run = 0              # frames of the current non-"none" run
        self.last_q_values = np.zeros((0, self.n_actions), dtype=np.float32)
        self.last_observations = np.zeros((0, self.model.in_features), dtype=np.float32)

    @property
    def frames_emitted(self) -> int:
        """Decisions made since the last :meth:`reset` (one per 25 ms frame)."""
        return self.extractor.frames_emitted

    @property
    def time_s(self) -> float:
        """Stamp of the last decided frame."""
        return self.extractor.time_s

    @property
    def sample_rate(self) -> int:
        """The audio rate :meth:`push` expects (16 kHz by default)."""
        return int(self.feature_config.sample_rate)

    def _own_state(self) -> np.ndarray:
        own = np.zeros(self.own_dim, dtype=np.float32)
        own[min(max(self._last_action, 0), self.n_actions - 1)] = 1.0
        max_run = self.model.own_action_max_run_s
        own[self.n_actions] = np.float32(min(self._run * self.hop_s, max_run) / max_run)
        return own

    def _advance_own(self, action: int) -> None:
        self._run = 0 if action == 0 else (self._run + 1 if action == self._last_action else 1)
        self._last_action = action

    # ---- decisions ----------------------------------------------------------------------------
    @torch.no_grad()
    def _q(self, obs: np.ndarray) -> np.ndarray:
        """Q-values of consecutive raw rows ``(k, F)``; carries the recurrent state."""
        net = self.model.net
        x = self.model.standardise(obs)
        group = self.group
        if self.model.recurrent:
            q, self._hidden = net(x[None], None if group is None else group, self._hidden)
            return q[0].numpy()
        return net(x, None if group is None else group.expand(x.shape[0])).numpy()

    def push(self, chunk: np.ndarray) -> np.ndarray:
        """Feed mono float audio at :attr:`sample_rate`; return the int64 actions ``(k,)`` of
        the ``k`` frames completed by it (in order; ``k`` may be 0).

        Args:
            chunk: any number of samples (1 sample to minutes).
        """
        rows = self.extractor.push(chunk)
        k = rows.shape[0]
        net = self.model.net
        if k == 0:
            self.last_q_values = np.zeros((0, self.n_actions), dtype=np.float32)
            self.last_observations = np.zeros((0, self.model.in_features), dtype=np.float32)
            return np.zeros(0, dtype=np.int64)
        was_training = net.training
        net.eval()
        try:
            if not self.own_dim:
                obs = rows
                q = self._q(obs)
                actions = q.argmax(-1).astype(np.int64)
            else:
                # each row's own-action columns depend on the decision of the row before
                obs = np.empty((k, rows.shape[1] + self.own_dim), dtype=np.float32)
                q = np.empty((k, self.n_actions), dtype=np.float32)
                actions = np.empty(k, dtype=np.int64)
                for i in range(k):
                    obs[i, : rows.shape[1]] = rows[i]
                    obs[i, rows.shape[1]:] = self._own_state()
                    q[i] = self._q(obs[i : i + 1])[0]
                    actions[i] = int(q[i].argmax())
                    self._advance_own(int(actions[i]))
        finally:
            net.train(was_training)
        self.last_q_values = np.asarray(q, dtype=np.float32)
        self.last_observations = np.asarray(obs, dtype=np.float32)
        return actions


def _config_differences(saved: Any, given: Any) -> str:
    a, b = asdict(saved), asdict(given)
    diff = [f"{k}: saved {a[k]!r}, given {b[k]!r}" for k in a if k not in _NUMERICALLY_IRRELEVANT and a[k] != b[k]]
    return "; ".join(diff)


def _name_difference(saved: list[str] | None, now: list[str]) -> str:
    saved = list(saved or [])
    for i, (x, y) in enumerate(zip(saved, now)):
        if x != y:
            return f"column {i} is {x!r} in the file, {y!r} here"
    return f"{len(saved)} names in the file, {len(now)} here"


__all__ = ["Listener"]
