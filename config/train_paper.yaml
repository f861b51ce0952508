# The paper's configuration, as faithfully as the text allows (Section IV, Algorithm 1).
name: paper
train_scenarios: [homogeneous]      # users uniform in [80,100]^2, the paper's training episodes
val_scenario: heterogeneous
state: paper                        # S_t = RSS temporal differences over L slots only
window: 3                           # L = 3
rss_unit: linear                    # e_t as received power
input_scale: 1.0e+6                 # differences of ~1e-6 W brought to O(1) (input normalisation)
action: polar_sigmoid               # sigmoid outputs scaled by V and 2*pi
random_warmup: true                 # the first L actions are random (footnote 2)
feature: gru                        # recurrent feature network F, shared by actor and critic
feature_dim: 64
hidden: [64, 64]                    # "double-layered" value and policy networks
twin_critic: false                  # plain DPG: one critic, no target smoothing, no policy delay
target_noise: 0.0
policy_delay: 1
target_update: hard                 # theta' = theta every C episodes
target_period: 10
gamma: 1.0
actor_lr: 1.0e-6
critic_lr: 1.0e-6
batch_size: 64
buffer_size: 15000
learning_starts: 64
exploration_noise: 0.1
reward_scale: 1.0
grad_clip: 0.0
episodes: 10000
num_envs: 16
updates_per_step: 16                # one update per transition, as in Algorithm 1
