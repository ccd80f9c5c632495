"""dyad: batch reinforcement learning of backchannels from recorded dyadic conversations."""

__version__ = "0.1.0"
