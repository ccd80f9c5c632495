# NFQ (Riedmiller 2005): targets over the whole set with Q_k frozen, then E epochs of fitting.
# The paper's baseline and the first step of its ablation (Figure 2).
# Keys = the fields of algorithms.config.AlgorithmConfig (see its docstring).
name: nfq
objective: td
target: iteration
sampling: epoch
optimizer: adam
lr: 0.001
gamma: 0.99
loss_function: smooth_l1
batch_size: 256
epochs: 20
iteration_epochs: 4
reinit_each_iteration: false
target_update_interval: 1000
double_dqn: false
replay_capacity: 50000
push_batch_size: null
learning_starts: null
eps_start: 1.0
eps_end: 0.1
eps_decay_fraction: 0.5
cql_alpha: 1.0
max_grad_norm: null
hidden:
- 100
- 25
activation: relu
recurrent: false
rnn_type: gru
rnn_hidden: 64
seq_len: 32
burn_in: 8
eval_every_steps: null
residual_max_samples: null
eval_chunk_size: 65536
checkpoint_every_steps: 1000
resume: true
logger: csv
log_dir: null
progress: true
