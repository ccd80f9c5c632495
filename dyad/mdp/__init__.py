"""The dyad MDP: the tuple schema, the dataset, folds, the two-agent env and offline collection."""
