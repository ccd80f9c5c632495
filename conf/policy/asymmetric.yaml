# One Q-network per group (group_key: role | speaker | agent).
# Keys = the fields of algorithms.config.PolicyConfig.
kind: asymmetric
group_key: role
n_groups: null
