# One Q-network shared by both agents (the paper's setting).
# Keys = the fields of algorithms.config.PolicyConfig.
kind: symmetric
group_key: role
n_groups: null
