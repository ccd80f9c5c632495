"""Batch RL algorithms for dyad: NFQ, offline DQN, batch-DQN (the paper's ablation), DRQN,
discrete CQL and behaviour cloning, with symmetric or asymmetric per-agent policies.

Input: any TensorDict in the tuple schema (``dyad.mdp.schema``). Output: a Q-function
``q_values(td) -> [N, A]`` and a per-epoch history (Bellman residual on train/held-out data).

Examples:
    >>> from algorithms import AlgorithmConfig, PolicyConfig, train
    >>> result = train(train_td, AlgorithmConfig(), PolicyConfig(), n_actions=2)   # doctest: +SKIP
    >>> result.qnet.q_values(test_td).shape                                        # doctest: +SKIP
"""

from algorithms.ablation import ABLATION, bellman_curves, run_ablation
from algorithms.bellman import residual_stats
from algorithms.checkpoint import TrainedQFunction, load_checkpoint, load_qfunction, save_checkpoint, save_qfunction
from algorithms.config import AlgorithmConfig, PolicyConfig
from algorithms.networks import GroupedQNetwork, QFunction, RecurrentQNetwork, make_mlp
from algorithms.presets import algorithm_preset
from algorithms.train import TIMING_KEYS, TrainResult, build_loss_module, build_qnetwork, train

__all__ = ["AlgorithmConfig", "PolicyConfig", "train", "TrainResult", "QFunction", "GroupedQNetwork",
           "RecurrentQNetwork", "make_mlp", "build_qnetwork", "build_loss_module", "residual_stats", "save_checkpoint",
           "load_checkpoint", "save_qfunction", "load_qfunction", "algorithm_preset", "TIMING_KEYS",
           "ABLATION", "run_ablation", "bellman_curves", "TrainedQFunction", "Listener"]


def __getattr__(name: str):
    # The Listener pulls in the streaming feature extractor (librosa, scipy.signal); training
    # code that never deploys a model should not pay that import.
    if name == "Listener":
        from algorithms.listener import Listener

        return Listener
    raise AttributeError(f"module 'algorithms' has no attribute {name!r}")
